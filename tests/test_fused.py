"""torchtrack.fused: the optional torch.compile of the cost's kernels falls back to eager on a
compiler failure, and compiled and eager costs agree."""
import pytest
import torch

from torchtrack import fused


def test_compile_failure_falls_back_to_eager_once(monkeypatch):
    calls = []

    @fused.fused
    def kernel(a, b):
        calls.append(1)
        return a * b + 1

    def broken(fn, **kw):
        def run(*a, **k):
            raise RuntimeError("no compiler here")
        return run

    monkeypatch.setattr(torch, "compile", broken)
    monkeypatch.setattr(fused, "_ENABLED", True)
    a, b = torch.arange(4.0), torch.full((4,), 2.0)
    with pytest.warns(RuntimeWarning, match="compiling kernel failed"):
        out = kernel(a, b)
    assert torch.equal(out, a * b + 1)
    out2 = kernel(a, b)                       # no second warning, still eager
    assert torch.equal(out2, a * b + 1) and len(calls) == 2
    monkeypatch.setattr(fused, "_ENABLED", False)
    assert torch.equal(kernel(a, b), a * b + 1)


@pytest.mark.slow
def test_compiled_cost_matches_eager(monkeypatch):
    """Cold compile takes about a minute: slow set (``pytest -m slow``)."""
    from helpers import random_pose

    from torchtrack import Camera
    from torchtrack.cost import Objective
    from torchtrack.data.synth import Renderer
    from torchtrack.image import compute_features
    cam = Camera.default(320, 240)
    r = Renderer("human", cam, seed=3)
    m = r.model
    g = torch.Generator().manual_seed(1)
    x = random_pose(m, g, batch=64)
    x[:, m.layout.index("root_tz")] = 4.0
    img = r.render(x[0]).image
    obj = Objective(m, cam, compute_features(img))
    eager = obj.evaluate(x)
    monkeypatch.setattr(fused, "_ENABLED", True)
    comp = obj.evaluate(x)
    assert torch.allclose(eager.cost, comp.cost, atol=1e-5, rtol=1e-4)
    for k in eager.terms:
        assert torch.allclose(eager.terms[k], comp.terms[k], atol=1e-5, rtol=1e-4), k
