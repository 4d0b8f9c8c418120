"""Camera, render(), render_tile() and write_image()."""
import numpy as np
import pytest

import kdrt
from conftest import scene_path
from meshes import icosphere


@pytest.fixture(scope="module")
def sphere_tree():
    v, f = icosphere(3)
    with kdrt.Scene.from_arrays(v, f, materials=[kdrt.Material(diffuse=(0.9, 0.2, 0.2))],
                                material=0) as scene:
        tree = kdrt.Tree.build(scene)
    yield tree
    tree.close()


def test_camera_parameters():
    with kdrt.Camera(eye=(0, 0, 5), look_at=(0, 0, 0), up=(0, 1, 0), fov=40, width=64,
                     height=32) as cam:
        eye, at, up = cam.view
        assert eye.tolist() == [0, 0, 5] and at.tolist() == [0, 0, 0] and up.tolist() == [0, 1, 0]
        assert cam.lens == (pytest.approx(40), 64, 32)
        cam.fov = 60
        assert cam.fov == pytest.approx(60)
        cam.set_size(20, 10)
        assert (cam.width, cam.height) == (20, 10)
        cam.set_view((1, 2, 3), (0, 0, 0), (0, 0, 1))
        assert cam.view[0].tolist() == [1, 2, 3]
        assert "size=20x10" in repr(cam)
    assert cam.closed and "closed" in repr(cam)


def test_camera_errors():
    with pytest.raises(kdrt.InvalidArgumentError, match="coincide"):
        kdrt.Camera(eye=(1, 1, 1), look_at=(1, 1, 1))
    with pytest.raises(kdrt.InvalidArgumentError):
        kdrt.Camera(fov=180)
    with pytest.raises(ValueError, match="3 components"):
        kdrt.Camera(eye=(0, 0))
    with pytest.raises(kdrt.InvalidArgumentError, match="out of range"):
        kdrt.Camera(width=2 ** 33)   # would wrap to 0 as a uint32
    cam = kdrt.Camera()
    with pytest.raises(kdrt.InvalidArgumentError):
        cam.set_size(0, 10)
    with pytest.raises(kdrt.InvalidArgumentError, match="out of range"):
        cam.set_size(640, 2 ** 32 + 480)
    with pytest.raises(kdrt.InvalidArgumentError):
        cam.zoom(-1)
    with pytest.raises(ValueError, match="direction"):
        cam.tilt("sideways", 10)
    with pytest.raises(kdrt.InvalidArgumentError):
        cam.ray(float("nan"), 0)
    cam.close()
    with pytest.raises(kdrt.InvalidStateError, match="closed"):
        cam.lens


def test_camera_navigation():
    cam = kdrt.Camera(eye=(0, 0, 10), look_at=(0, 0, 0), fov=45, width=40, height=30)
    cam.zoom(2)
    assert cam.view[0] == pytest.approx([0, 0, 5])
    cam.tilt("left", 30)
    cam.tilt("right", 30)
    assert cam.view[1] == pytest.approx([0, 0, 0], abs=1e-5)
    cam.orbit("left", 90)
    eye = cam.view[0]
    assert np.linalg.norm(eye) == pytest.approx(5, rel=1e-5) and abs(eye[2]) < 1e-4
    cam.orbit("up", 10, centre=(0, 0, 0))
    cam.fit((-1, -1, -1), (1, 1, 1))
    assert cam.view[1] == pytest.approx([0, 0, 0], abs=1e-5)
    v, f = icosphere(1)
    with kdrt.Scene.from_arrays(v + 3, f) as scene:
        cam.fit_scene(scene)
        assert cam.view[1] == pytest.approx([3, 3, 3], abs=1e-3)
        cam.fit(scene)
    with kdrt.Scene.create() as empty, pytest.raises(kdrt.InvalidArgumentError):
        cam.fit_scene(empty)
    other = cam.share()
    cam.close()
    assert other.width == 40
    other.close()


def test_camera_rays_match_the_c_camera():
    with kdrt.Camera(eye=(1, 2, 6), look_at=(0, 0.5, 0), up=(0, 1, 0.2), fov=50, width=17,
                     height=11) as cam:
        o, d = cam.rays()
        assert o.shape == d.shape == (17 * 11, 3) and d.dtype == np.float32
        for j in (0, 5, 10):
            for i in (0, 8, 16):
                org, direction = cam.ray(i + 0.5, j + 0.5)
                np.testing.assert_allclose(o[j * 17 + i], org, atol=1e-6)
                np.testing.assert_allclose(d[j * 17 + i], direction, atol=2e-6)


def test_render(sphere_tree):
    cam = kdrt.Camera(eye=(0, 0, 4), look_at=(0, 0, 0), fov=40, width=48, height=32)
    img, stats = kdrt.render(sphere_tree, cam, threads=2, return_stats=True)
    assert img.shape == (32, 48, 3) and img.dtype == np.float32
    assert stats.primary_rays == 48 * 32 and stats.seconds >= 0
    centre, corner = img[16, 24], img[0, 0]
    assert centre[0] > centre[1] and centre[0] > 0.05  # red sphere, lit by the headlight
    np.testing.assert_array_equal(corner, [0, 0, 0])   # background
    # the same image for any thread count, and with an options object
    opts = kdrt.RenderOptions(threads=1, schedule="static")
    np.testing.assert_array_equal(kdrt.render(sphere_tree, cam, opts), img)
    bright = kdrt.render(sphere_tree, cam, background=(0, 0, 1), aa_mode="adaptive",
                         shadows=False)
    assert bright[0, 0].tolist() == [0, 0, 1]
    cam.close()


def test_render_progress(sphere_tree):
    cam = kdrt.Camera(eye=(0, 0, 4), look_at=(0, 0, 0), fov=40, width=96, height=64)
    ref = kdrt.render(sphere_tree, cam, threads=1, tile_size=8)
    seen = []
    img = kdrt.render(sphere_tree, cam, threads=1, tile_size=8, progress=seen.append)
    np.testing.assert_array_equal(img, ref)
    assert len(seen) >= 50 and seen[-1] == 1.0 and seen == sorted(seen)
    calls = []

    def stop(f):
        calls.append(f)
        return len(calls) >= 2
    with pytest.raises(kdrt.CancelledError):
        kdrt.render(sphere_tree, cam, threads=1, tile_size=8, progress=stop)
    assert len(calls) == 2

    def boom(f):
        raise KeyError("from the callback")
    with pytest.raises(KeyError):
        kdrt.render_tile(sphere_tree, cam, 0, 0, 48, 32, threads=1, tile_size=8, progress=boom)
    tile_seen = []
    kdrt.render_tile(sphere_tree, cam, 0, 0, 48, 32, tile_size=8, progress=tile_seen.append)
    assert tile_seen[-1] == 1.0
    cam.close()


def test_render_tile_is_the_same_region(sphere_tree):
    cam = kdrt.Camera(eye=(0, 0, 4), look_at=(0, 0, 0), fov=40, width=40, height=30)
    full = kdrt.render(sphere_tree, cam, aa_mode="jitter", aa_grid=2, seed=3)
    tile, st = kdrt.render_tile(sphere_tree, cam, 10, 5, 16, 12, aa_mode="jitter", aa_grid=2,
                                seed=3, return_stats=True)
    assert tile.shape == (12, 16, 3)
    np.testing.assert_array_equal(tile, full[5:17, 10:26])
    with pytest.raises(kdrt.InvalidArgumentError):
        kdrt.render_tile(sphere_tree, cam, 30, 25, 16, 12)
    with pytest.raises(ValueError):
        kdrt.render_tile(sphere_tree, cam, 0, 0, 0, 4)


def test_render_argument_errors(sphere_tree):
    cam = kdrt.Camera(width=8, height=8)
    with pytest.raises(TypeError, match="no field"):
        kdrt.render(sphere_tree, cam, colour=1)
    with pytest.raises(TypeError, match="Tree"):
        kdrt.render(cam, cam)
    with pytest.raises(TypeError, match="Camera"):
        kdrt.render(sphere_tree, sphere_tree)
    with pytest.raises(TypeError, match="either"):
        kdrt.render(sphere_tree, cam, kdrt.RenderOptions(), max_depth=2)
    with pytest.raises(kdrt.InvalidArgumentError):
        kdrt.render(sphere_tree, cam, aa_grid=0, aa_mode="uniform")
    with pytest.raises(KeyError):
        kdrt.RenderOptions(aa_mode="supersample")
    cam.close()


def test_write_image_formats(tmp_path):
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 2, (7, 5, 3)).astype(np.float32)
    kdrt.write_image(tmp_path / "a.pfm", img)
    np.testing.assert_array_equal(kdrt.read_pfm(tmp_path / "a.pfm"), img)
    kdrt.write_image(tmp_path / "a.png", img)
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    kdrt.write_image(tmp_path / "a.out", img.astype(np.float64), format="ppm")
    data = (tmp_path / "a.out").read_bytes()
    assert data.startswith(b"P6") and len(data) >= 7 * 5 * 3
    kdrt.write_image(tmp_path / "a.hdr", img)
    hdr = (tmp_path / "a.hdr").read_bytes()
    assert hdr.startswith(b"#?RADIANCE\n") and b"\n-Y 7 +X 5\n" in hdr
    # width 5 < 8: flat RGBE pixels after the header, each within 1/256 of its brightest channel
    px = np.frombuffer(hdr[hdr.index(b"+X 5\n") + 5:], np.uint8).reshape(7, 5, 4).astype(np.float64)
    back = (px[:, :, :3] + 0.5) * np.exp2(px[:, :, 3:] - 136.0)
    assert np.all(np.abs(back - img) <= img.max(axis=2, keepdims=True) / 256)
    kdrt.write_image(tmp_path / "grey.pfm", img[:, :, 0])
    assert kdrt.read_pfm(tmp_path / "grey.pfm").shape == (7, 5, 3)
    with pytest.raises(kdrt.InvalidArgumentError):
        kdrt.write_image(tmp_path / "a.xyz", img)
    with pytest.raises(kdrt.KdrtIOError):
        kdrt.write_image(tmp_path / "missing-dir" / "a.png", img)
    with pytest.raises(ValueError, match="shape"):
        kdrt.write_image(tmp_path / "b.png", np.zeros((4, 4, 4)))
    with pytest.raises(TypeError, match="numeric"):
        kdrt.write_image(tmp_path / "c.png", np.array([[["a"] * 3]]))
    with pytest.raises(ValueError, match="format"):
        kdrt.write_image(tmp_path / "d.png", img, format="gif")


def test_render_shared_cornell_box(tmp_path):
    with kdrt.Scene.load(scene_path("cornell-box/CornellBox-Original.obj")) as scene, \
            kdrt.Tree.build(scene) as tree, \
            kdrt.Camera(eye=(0, 1, 3.5), look_at=(0, 1, 0), fov=45, width=64,
                        height=64) as cam:
        img = kdrt.render(tree, cam)
        assert np.isfinite(img).all() and img.mean() > 0.01
        kdrt.write_image(tmp_path / "cornell.png", img)
        assert (tmp_path / "cornell.png").stat().st_size > 100
