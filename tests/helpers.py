"""Helpers shared by the tests."""
import torch


def random_pose(model, gen, shape=True, batch=None):
    """Random x within the prior box (x_d, x_i) and the joint limits (x_a), root in front of the camera."""
    L = model.layout
    n = 1 if batch is None else batch
    lo, hi = L.prior_lower.to(model.dtype), L.prior_upper.to(model.dtype)
    r = torch.rand(n, L.dim, generator=gen, dtype=model.dtype)
    x = lo + (hi - lo) * r
    root = L.mask("root")
    base = L.default.to(model.dtype).expand(n, -1)
    x = torch.where(root, base, x)
    x[:, L.index("root_yaw")] = (torch.rand(n, generator=gen, dtype=model.dtype) - 0.5) * 6
    x[:, L.index("root_pitch")] = (torch.rand(n, generator=gen, dtype=model.dtype) - 0.5) * 0.6
    x[:, L.index("root_roll")] = (torch.rand(n, generator=gen, dtype=model.dtype) - 0.5) * 0.6
    x[:, L.index("root_tx")] = (torch.rand(n, generator=gen, dtype=model.dtype) - 0.5) * 0.4
    if not shape:
        x = torch.where(L.mask("x_d") | L.mask("x_i"), base, x)
    else:
        for i, name in enumerate(L.names):
            if name.endswith("bend_k"):
                x[:, i] = (torch.rand(n, generator=gen, dtype=model.dtype) - 0.5) * 2
    return x[0] if batch is None else x



def body_beside_scene(tx: float, elbow: float):
    """A body rendered at two poses over a known background, and a pose beside it: camera (320×240),
    renderer (its ``background`` the empty scene), model, x0 (frame 0's pose), frames f0, f1 (f1
    with the root moved by ``tx`` m and the left elbow at ``elbow`` rad), and ``aside``: x0 moved
    1.2 m sideways, its nodes on the background."""
    from torchtrack import BodyModel, Camera
    from torchtrack.data.synth import Renderer
    cam = Camera.default(320, 240)
    r = Renderer("human", cam, seed=3, noise=2.0)
    m = BodyModel("human")
    L = m.layout
    x0 = L.vector({"root_tz": 4.0, "l_elbow_flex": 0.6})
    x1 = L.vector({"root_tz": 4.0, "root_tx": tx, "l_elbow_flex": elbow})
    aside = x0.clone()
    aside[L.index("root_tx")] += 1.2
    return cam, r, m, x0, r.render(x0).image, r.render(x1).image, aside
