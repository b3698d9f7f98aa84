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

