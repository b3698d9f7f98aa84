"""Camera projection against known geometry and finite differences; camera.json errors."""
import json
import math

import pytest
import torch

from torchtrack import Camera, InputError


def cam64():
    K = [[700.0, 0.5, 321.0], [0, 690.0, 243.0], [0, 0, 1]]
    ang = 0.3
    R = [[math.cos(ang), 0, math.sin(ang)], [0, 1, 0], [-math.sin(ang), 0, math.cos(ang)]]
    return Camera(K, R, [0.1, -0.2, 0.5], 640, 480, 25.0, dtype=torch.float64)


def test_optical_axis_projects_to_principal_point():
    cam = cam64()
    for d in (0.5, 3.0, 40.0):
        p_cam = torch.tensor([0.0, 0.0, d], dtype=torch.float64)
        p_world = cam.R.T @ (p_cam - cam.t)
        uv, z = cam.project(p_world[None, None])
        assert torch.allclose(uv[0, 0], cam.K[:2, 2], atol=1e-9)
        assert abs(z.item() - d) < 1e-9


def test_projection_formula_and_batching():
    cam = cam64()
    pts = torch.randn(3, 5, 3, dtype=torch.float64) + torch.tensor([0, 0, 4.0], dtype=torch.float64)
    uv, z = cam.project(pts)
    pc = pts @ cam.R.T + cam.t
    u = (700 * pc[..., 0] + 0.5 * pc[..., 1]) / pc[..., 2] + 321
    v = 690 * pc[..., 1] / pc[..., 2] + 243
    assert torch.allclose(uv[..., 0], u) and torch.allclose(uv[..., 1], v) and torch.allclose(z, pc[..., 2])


def test_project_jacobian_matches_finite_differences():
    cam = cam64()
    g = torch.Generator().manual_seed(0)            # seeded: an unseeded draw put a point near z = 0 once
    p = torch.randn(7, 3, dtype=torch.float64, generator=g) * 0.5 + torch.tensor([0, 0, 3.0], dtype=torch.float64)
    J = cam.project_jacobian(p)
    h = 1e-6
    for j in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[j] = h
        fd = (cam.project(p + e)[0] - cam.project(p - e)[0]) / (2 * h)
        assert torch.allclose(J[..., j], fd, atol=1e-5)


def test_cached_extrinsics_follow_changes_and_dtypes():
    """The camera keeps R, Rᵀ and t per dtype and device: projections follow an R or t changed in
    place or replaced, and a float64 point gets float64 results from a float32 camera."""
    cam = Camera.look_at([1.0, -0.5, -3.0], [0, 0, 0])
    p = torch.tensor([[0.1, 0.2, 0.3], [-0.2, 0.1, 0.5]])
    uv0 = cam.project(p)[0]
    fresh = lambda c: Camera(c.K.clone(), c.R.clone(), c.t.clone(), c.width, c.height)  # noqa: E731
    cam.t += torch.tensor([0.1, 0.0, 0.2])                             # in place
    assert not torch.allclose(cam.project(p)[0], uv0)
    assert torch.equal(cam.project(p)[0], fresh(cam).project(p)[0])
    assert torch.equal(cam.project_jacobian(p), fresh(cam).project_jacobian(p))
    cam.R = Camera.look_at([0.0, 0.0, -3.0], [0, 0, 0]).R               # replaced
    assert torch.equal(cam.to_camera(p), fresh(cam).to_camera(p))
    assert torch.equal(cam.project_jacobian(p), fresh(cam).project_jacobian(p))
    p64 = p.double()
    assert cam.to_camera(p64).dtype == torch.float64 and cam.project_jacobian(p64).dtype == torch.float64
    assert torch.allclose(cam.to_camera(p64), p64 @ cam.R.double().T + cam.t.double())
    with torch.inference_mode():                                        # a camera of inference tensors
        made = Camera.default(64, 48, dtype=torch.float64).to(dtype=torch.float32)
        uv, _ = made.project(p)
        assert torch.equal(made.project_jacobian(p), fresh(made).project_jacobian(p))
    assert torch.allclose(uv, fresh(made).project(p)[0])
    R = cam.R.clone().requires_grad_(True)                              # derivatives through the pose
    moving = Camera(cam.K, R, cam.t, cam.width, cam.height)
    for _ in range(2):                                                  # no cached graph between passes
        moving.project(p)[0].sum().backward()
    assert R.grad is not None and torch.isfinite(R.grad).all()


def test_look_at_centres_target_and_keeps_rows_vertical():
    cam = Camera.look_at([2.0, -1.5, -3.0], [0.0, 0.0, 4.0], 640, 480, dtype=torch.float64)
    uv, z = cam.project(torch.tensor([[0.0, 0.0, 4.0]], dtype=torch.float64))
    assert torch.allclose(uv[0], cam.K[:2, 2], atol=1e-9) and z[0] > 0
    below, _ = cam.project(torch.tensor([[0.0, 1.0, 4.0]], dtype=torch.float64))  # world y is down
    assert below[0, 1] > uv[0, 1]
    assert torch.allclose(cam.center, torch.tensor([2.0, -1.5, -3.0], dtype=torch.float64))


def test_json_roundtrip(tmp_path):
    cam = cam64()
    cam.save(tmp_path / "camera.json")
    c2 = Camera.load(tmp_path / "camera.json", dtype=torch.float64)
    assert torch.allclose(c2.K, cam.K) and torch.allclose(c2.R, cam.R) and torch.allclose(c2.t, cam.t)
    assert (c2.width, c2.height, c2.fps) == (640, 480, 25.0)


GOOD = {"K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]], "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "t": [0, 0, 0], "width": 640, "height": 480, "fps": 30}


@pytest.mark.parametrize("change,field", [
    ({"K": [[500, 0], [0, 500]]}, "K"),
    ({"K": [[-5, 0, 320], [0, 500, 240], [0, 0, 1]]}, "K"),
    ({"K": "nope"}, "K"),
    ({"R": [[1, 0, 0], [0, 2, 0], [0, 0, 1]]}, "R"),
    ({"t": [0, float("nan"), 0]}, "t"),
    ({"width": 0}, "width"),
    ({"height": 480.5}, "height"),
    ({"fps": -1}, "fps"),
])
def test_bad_camera_json_names_file_field_value(tmp_path, change, field):
    d = dict(GOOD)
    d.update(change)
    p = tmp_path / "camera.json"
    p.write_text(json.dumps(d))
    with pytest.raises(InputError) as e:
        Camera.load(p)
    msg = str(e.value)
    assert str(p) in msg and f"field '{field}'" in msg


def test_missing_and_malformed_camera_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        Camera.load(tmp_path / "nope.json")
    p = tmp_path / "camera.json"
    p.write_text("{bad json")
    with pytest.raises(InputError, match="not valid JSON"):
        Camera.load(p)
    p.write_text(json.dumps({k: v for k, v in GOOD.items() if k != "K"}))
    with pytest.raises(InputError, match="field 'K': missing"):
        Camera.load(p)


def test_unproject_inverts_project():
    cam = Camera.look_at([0.5, -1.0, -3.0], [0.0, 0.0, 1.0], 320, 240, fov_deg=60)
    g = torch.Generator().manual_seed(0)
    pts = torch.randn(2, 5, 3, generator=g, dtype=torch.float64) + torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    cam = cam.to(dtype=torch.float64)
    uv, z = cam.project(pts)
    assert torch.allclose(cam.unproject(uv, z), pts, atol=1e-9)


@pytest.mark.parametrize("world", ["y_down", "z_up", "y_up", "x_up"])
def test_gravity_aligned_world_puts_up_along_minus_y(world):
    """Whatever axis camera.json's world calls up, the aligned world has it along −y, the camera
    and its projections unchanged; a y-down world is left as it is."""
    base = Camera.look_at([1.0, -1.5, -3.0], [0.0, -0.9, 0.0], dtype=torch.float64)   # y down, looking down a little
    Q0 = {"y_down": torch.eye(3), "z_up": torch.tensor([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
          "y_up": torch.tensor([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]),
          "x_up": torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])}[world].double()   # y-down world → this one
    cam = Camera(base.K, base.R @ Q0.T, base.t, dtype=torch.float64)
    aligned, Q = cam.gravity_aligned()
    assert torch.allclose(Q.double() @ Q0, torch.eye(3, dtype=torch.float64))        # back to the y-down world
    assert torch.allclose(aligned.R, base.R) and torch.allclose(aligned.t, base.t)
    p = torch.randn(20, 3, dtype=torch.float64) + torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64)
    uv0, z0 = cam.project(p @ Q0.T)
    uv1, z1 = aligned.project(p @ Q0.T @ Q.double().T)
    assert torch.allclose(uv0, uv1) and torch.allclose(z0, z1)
    if world == "y_down":
        assert torch.equal(Q, torch.eye(3, dtype=Q.dtype))


def test_resized_camera_projects_to_the_resampled_pixels():
    """Resampling the image by s moves a pixel centre u to s (u + ½) − ½ (pixel centres at integers)."""
    cam = cam64()
    small = cam.resized(320, 200)
    p = torch.randn(10, 3, dtype=torch.float64) + torch.tensor([0.0, 0.0, 4.0], dtype=torch.float64)
    uv, z = cam.project(p)
    uv2, z2 = small.project(p)
    s = torch.tensor([320 / 640, 200 / 480], dtype=torch.float64)
    assert torch.allclose(uv2, s * (uv + 0.5) - 0.5) and torch.allclose(z2, z)
    assert (small.width, small.height) == (320, 200)


def test_gravity_aligned_keeps_a_steep_camera_in_a_y_down_world():
    """A camera looking down by 55° in torchtrack's y-down world (the image's up is nearer to the
    horizontal than to the vertical) keeps its world; in a z-up world it does not, and the 45°
    rule applies there."""
    a = math.radians(55)
    eye = torch.tensor([0.0, -3.0 * math.tan(a), -3.0])           # above (y down) and in front
    cam = Camera.look_at(eye.tolist(), [0.0, 0.0, 0.0], dtype=torch.float64)
    aligned, Q = cam.gravity_aligned()
    assert torch.equal(Q, torch.eye(3, dtype=Q.dtype)) and torch.allclose(aligned.R, cam.R)
    level = Camera.look_at([0.5, -1.0, -3.0], [0.0, -0.9, 0.0], dtype=torch.float64)
    Q0 = torch.tensor([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=torch.float64)   # y-down → z-up
    _, Q = Camera(level.K, level.R @ Q0.T, level.t, dtype=torch.float64).gravity_aligned()
    assert torch.allclose(Q.double() @ Q0, torch.eye(3, dtype=torch.float64))
