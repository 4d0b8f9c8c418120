"""Handles are released: thousands of create/close cycles do not grow the process."""
import gc
import os

import pytest

import kdrt
from meshes import icosphere, random_rays

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_bytes():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE


pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/statm"),
                                reason="needs /proc/self/statm (Linux)")


def growth(cycle, warmup=200, count=3000):
    # AddressSanitizer (make sanitize preloads libasan for this suite) keeps freed memory in its
    # quarantine, so RSS grows whatever the code does; there LeakSanitizer checks the C suites.
    if "libasan" in os.environ.get("LD_PRELOAD", ""):
        pytest.skip("RSS growth is not measurable under AddressSanitizer's quarantine")
    for _ in range(warmup):
        cycle()
    gc.collect()
    before = rss_bytes()
    for _ in range(count):
        cycle()
    gc.collect()
    return rss_bytes() - before


V, F = icosphere(2)  # 320 triangles: a leaked scene + tree is well over 30 kB
O, D = random_rays(256)
LIMIT = 8 << 20  # 3000 leaked cycles would exceed this many times over


def test_scene_tree_cycles_do_not_leak(tmp_path):
    def cycle():
        with kdrt.Scene.from_arrays(V, F, materials=[kdrt.Material()], material=0,
                                    lights=[kdrt.Light()]) as scene:
            pos = scene.positions
            with kdrt.Tree.build(scene, threads=1) as tree:
                tree.intersect(O, D, threads=1)
                tree.occluded(O, D, threads=1)
                s = tree.scene
            del pos, s

    assert growth(cycle) < LIMIT


def test_objects_dropped_without_close_are_released():
    def cycle():
        scene = kdrt.Scene.from_arrays(V, F)
        tree = kdrt.Tree.build(scene, threads=1)
        cam = kdrt.Camera(width=4, height=4)
        del scene, tree, cam  # __del__ releases

    assert growth(cycle) < LIMIT


def test_load_and_camera_cycles_do_not_leak(tmp_path):
    path = tmp_path / "s.kdtree"
    with kdrt.Scene.from_arrays(V, F) as scene, kdrt.Tree.build(scene) as tree:
        tree.save(path)
    obj = tmp_path / "s.obj"
    obj.write_text("".join("v %g %g %g\n" % tuple(p) for p in V)
                   + "".join("f %d %d %d\n" % tuple(t + 1) for t in F))

    def cycle():
        with kdrt.Tree.load(path) as tree, kdrt.Camera(width=8, height=8) as cam:
            cam.fit(tree.scene)
            kdrt.render(tree, cam, threads=1)
        with kdrt.Scene.load(obj) as s:
            s.info

    assert growth(cycle, warmup=100, count=1500) < LIMIT


def test_error_paths_do_not_leak(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nf 1 2 3\n")

    def cycle():
        with pytest.raises(kdrt.ParseError):
            kdrt.Scene.load(bad)
        with pytest.raises(kdrt.CancelledError):
            with kdrt.Scene.from_arrays(V, F) as scene:
                kdrt.Tree.build(scene, threads=1, progress=lambda f: True)

    assert growth(cycle, warmup=100, count=2000) < LIMIT
