"""Tree.save / Tree.load of .kdtree files, verification, description and damage."""
import numpy as np
import pytest

import kdrt
from conftest import scene_path
from meshes import icosphere, random_rays


@pytest.fixture
def saved(tmp_path):
    v, f = icosphere(2)
    with kdrt.Scene.from_arrays(v, f, materials=[("glass", kdrt.Material(ior=1.5, illum=7))],
                                material=0, lights=[kdrt.Light(position=(0, 3, 0))]) as scene:
        scene_hash = scene.hash
        with kdrt.Tree.build(scene) as tree:
            path = tmp_path / "sphere.kdtree"
            tree.save(path)
            assert tree.scene_hash == scene_hash
            o, d = random_rays(500)
            hits = tree.intersect(o, d)
            stats = tree.stats.to_dict()
    return path, scene_hash, (o, d, hits), stats


def test_save_and_load(saved):
    path, scene_hash, (o, d, hits), stats = saved
    with kdrt.Tree.load(path) as tree:
        assert tree.scene_hash == scene_hash
        got = tree.intersect(o, d)
        for a, b in zip(got, hits):
            np.testing.assert_array_equal(a, b)
        st = tree.stats.to_dict()
        assert st["build_seconds"] == 0
        for key in ("node_count", "leaf_count", "triangle_refs", "max_depth"):
            assert st[key] == stats[key]
        scene = tree.scene
        assert scene.hash == scene_hash
        assert scene.material(0).name == "glass" and scene.material(0).ior == 1.5
        assert scene.info.light_count == 1
        pos = scene.positions  # borrowed from the memory-mapped file
        assert pos.shape == (162, 3)
    # tree closed, the mapping stays alive for the view and the scene
    assert pos.shape == (162, 3) and np.isfinite(pos).all()
    scene.close()


def test_verify_and_describe(saved):
    path = saved[0]
    assert kdrt.verify_file(path) is None
    text = kdrt.file_info(path)
    assert isinstance(text, str) and len(text) > 40
    info = kdrt.file_info(path, json=True)
    assert isinstance(info, dict) and "format_version" in info and "sections" in info


def test_missing_file(tmp_path):
    with pytest.raises(kdrt.KdrtIOError) as e:
        kdrt.Tree.load(tmp_path / "none.kdtree")
    assert "none.kdtree" in str(e.value) and isinstance(e.value, OSError)
    with pytest.raises(kdrt.KdrtIOError):
        kdrt.verify_file(tmp_path / "none.kdtree")
    with pytest.raises(kdrt.KdrtIOError):
        kdrt.Tree.build(kdrt.Scene.from_arrays(*icosphere(0))).save(tmp_path / "no" / "x.kdtree")


def test_not_a_kdtree_file(tmp_path):
    p = tmp_path / "junk.kdtree"
    p.write_bytes(b"this is not a kdtree file at all" * 100)
    with pytest.raises((kdrt.FormatError, kdrt.VersionError)):
        kdrt.Tree.load(p)
    p.write_bytes(b"")
    with pytest.raises((kdrt.FormatError, kdrt.KdrtIOError)):
        kdrt.Tree.load(p)


def test_corrupt_kdtree_file(saved, tmp_path):
    path = saved[0]
    data = bytearray(path.read_bytes())
    # a flipped byte in the body: a checksum (or the structure) must catch it
    body = bytearray(data)
    body[len(body) // 2] ^= 0x5A
    bad = tmp_path / "flipped.kdtree"
    bad.write_bytes(bytes(body))
    with pytest.raises((kdrt.ChecksumError, kdrt.FormatError)) as e:
        kdrt.Tree.load(bad)
    assert "flipped.kdtree" in str(e.value)
    with pytest.raises((kdrt.ChecksumError, kdrt.FormatError)):
        kdrt.verify_file(bad)
    with pytest.raises((kdrt.ChecksumError, kdrt.FormatError)):
        kdrt.file_info(bad)
    # truncated
    short = tmp_path / "short.kdtree"
    short.write_bytes(bytes(data[: len(data) // 3]))
    with pytest.raises(kdrt.FormatError):
        kdrt.Tree.load(short)


def test_shared_scene_round_trip(tmp_path):
    with kdrt.Scene.load(scene_path("suzanne.obj")) as scene, kdrt.Tree.build(scene) as tree:
        tree.save(tmp_path / "suzanne.kdtree")
        h = scene.hash
    with kdrt.Tree.load(tmp_path / "suzanne.kdtree") as loaded:
        assert loaded.scene_hash == h
        assert loaded.scene.info.triangle_count == 968
