"""Scene: creation from arrays and OBJ files, materials, lights, borrowed arrays, errors."""
import gc

import numpy as np
import pytest

import kdrt
from conftest import scene_path
from meshes import icosphere

QUAD_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
QUAD_F = np.array([[0, 1, 2], [0, 2, 3]])


def test_create_empty():
    with kdrt.Scene.create() as scene:
        info = scene.info
        assert info.triangle_count == 0 and info.vertex_count == 0
        assert info.material_count == 0 and info.light_count == 0
        assert len(scene) == 0
        assert scene.positions.shape == (0, 3)
        assert scene.indices.shape == (0, 3)
    assert scene.closed
    assert "closed" in repr(scene)


def test_add_mesh_and_info():
    with kdrt.Scene.create() as scene:
        assert scene.add_mesh(QUAD_V, QUAD_F) == 0
        assert scene.add_mesh(QUAD_V + 2, QUAD_F) == 2
        info = scene.info
        assert info.triangle_count == 4 and info.vertex_count == 8
        assert info.normal_count == 0 and info.texcoord_count == 0
        assert tuple(info.bounds_min) == (0, 0, 0)
        assert tuple(info.bounds_max) == (3, 3, 2)
        assert info.memory_bytes > 0
        assert info.to_dict()["triangle_count"] == 4
        assert "4 triangles" in repr(scene)
        v, m = scene.triangle(3)
        np.testing.assert_array_equal(v, QUAD_V[[0, 2, 3]] + 2)
        assert m is None


def test_add_mesh_accepts_lists_and_other_dtypes():
    with kdrt.Scene.create() as scene:
        scene.add_mesh(QUAD_V.astype(np.float64).tolist(), [0, 1, 2, 0, 2, 3])
        assert scene.info.triangle_count == 2


def test_normals_and_texcoords():
    n = np.tile([0, 0, 1], (4, 1))
    uv = QUAD_V[:, :2]
    with kdrt.Scene.from_arrays(QUAD_V, QUAD_F, normals=n, texcoords=uv) as scene:
        info = scene.info
        assert info.normal_count == 4 and info.texcoord_count == 4
    with pytest.raises(ValueError, match="one row per vertex"):
        kdrt.Scene.from_arrays(QUAD_V, QUAD_F, normals=n[:3])
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        kdrt.Scene.from_arrays(QUAD_V, QUAD_F, texcoords=np.zeros((4, 3)))


def test_add_mesh_errors():
    with kdrt.Scene.create() as scene:
        with pytest.raises(ValueError, match=r"\(N, 3\)"):
            scene.add_mesh(np.zeros((4, 2), np.float32), QUAD_F)
        with pytest.raises(ValueError, match=r"\(N, 3\)"):
            scene.add_mesh(QUAD_V, np.zeros((2, 4), int))
        with pytest.raises(kdrt.InvalidArgumentError, match="out of range"):
            scene.add_mesh(QUAD_V, [[0, 1, 4]])
        with pytest.raises(kdrt.InvalidArgumentError, match="out of range"):
            scene.add_mesh(QUAD_V, [[0, 1, -1]])
        bad = QUAD_V.copy()
        bad[1, 1] = np.nan
        with pytest.raises(kdrt.InvalidArgumentError, match="NaN"):
            scene.add_mesh(bad, QUAD_F)
        with pytest.raises(kdrt.InvalidArgumentError, match="material"):
            scene.add_mesh(QUAD_V, QUAD_F, material=3)
        with pytest.raises(TypeError, match="integer"):
            scene.add_mesh(QUAD_V, QUAD_F.astype(np.float32))
        with pytest.raises(ValueError):  # a non-numeric array is a clear error, not a crash
            scene.add_mesh("not an array", QUAD_F)
        assert scene.info.triangle_count == 0  # failures leave the scene unchanged


def test_materials():
    red = kdrt.Material(diffuse=(1, 0, 0), shininess=50)
    assert tuple(red.diffuse) == (1, 0, 0) and red.shininess == 50
    default = kdrt.Material()
    assert tuple(default.diffuse) == pytest.approx((0.8, 0.8, 0.8))
    assert default.illum == 2 and default.ior == 1
    with pytest.raises(TypeError, match="no field"):
        kdrt.Material(colour=(1, 1, 1))
    with kdrt.Scene.from_arrays(QUAD_V, QUAD_F, materials=[("red", red), {"diffuse": (0, 1, 0)}],
                                material=0) as scene:
        assert scene.info.material_count == 2
        assert scene.material_name(0) == "red"
        assert scene.material_name(1)  # a generated name
        assert scene.material_name(9) is None
        m = scene.material(0)
        assert m.name == "red" and tuple(m.diffuse) == (1, 0, 0)
        assert scene.triangle(0)[1] == 0
        assert [x.name for x in scene.materials][0] == "red"
        idx = scene.add_material(name="blue", diffuse=(0, 0, 1))
        assert idx == 2 and scene.material(2).name == "blue"
        scene.set_material(1, kdrt.Material(diffuse=(0.5, 0.5, 0.5), illum=3))
        assert scene.material(1).illum == 3
        with pytest.raises(kdrt.InvalidArgumentError):
            scene.set_material(7, red)
        with pytest.raises(kdrt.InvalidArgumentError, match="[Nn]a[Nn]"):
            scene.add_material(diffuse=(np.nan, 0, 0))
        with pytest.raises(kdrt.InvalidArgumentError):
            scene.material(99)
        with pytest.raises(TypeError):
            scene.set_material(0, "red")
    assert "name='red'" in repr(m)


def test_default_material(tmp_path):
    with kdrt.Scene.from_arrays(QUAD_V, QUAD_F) as scene:
        assert tuple(scene.default_material.diffuse) == pytest.approx((0.8, 0.8, 0.8))
        scene.default_material = {"diffuse": (1, 0, 0), "specular": (0, 0, 0)}
        assert tuple(scene.default_material.diffuse) == (1, 0, 0)
        with pytest.raises(kdrt.InvalidArgumentError, match="[Nn]a[Nn]"):
            scene.default_material = kdrt.Material(diffuse=(np.nan, 0, 0))
        assert tuple(scene.default_material.diffuse) == (1, 0, 0)  # unchanged by the refusal
        with pytest.raises(TypeError):
            scene.default_material = "red"
        # a quad without materials seen from above, lit from above: red only
        with kdrt.Tree.build(scene) as tree, kdrt.Camera((0.5, 0.5, 2), (0.5, 0.5, 0), (0, 1, 0),
                                                         40, 8, 8) as cam:
            img = kdrt.render(tree, cam)
            assert img[..., 0].max() > 0.1
            assert img[..., 1].max() == 0 and img[..., 2].max() == 0
            # not stored in .kdtree files: the loaded scene has the built-in default again
            path = str(tmp_path / "quad.kdtree")
            tree.save(path)
            with kdrt.Tree.load(path) as loaded:
                assert tuple(loaded.scene.default_material.diffuse) == pytest.approx((0.8, 0.8, 0.8))


def test_lights():
    with kdrt.Scene.create() as scene:
        a = scene.add_light(kdrt.Light("point", position=(0, 2, 0), intensity=3))
        b = scene.add_light(type="spot", position=(1, 1, 1), direction=(0, -1, 0),
                            cone_angle=0.5)
        c = scene.add_light({"type": "area", "edge_u": (1, 0, 0), "edge_v": (0, 0, 1)})
        assert (a, b, c) == (0, 1, 2)
        assert scene.info.light_count == 3
        assert scene.light(1).type_name == "spot"
        assert scene.light(0).intensity == 3
        scene.remove_light(0)
        assert [x.type_name for x in scene.lights] == ["spot", "area"]
        with pytest.raises(kdrt.InvalidArgumentError):
            scene.remove_light(5)
        with pytest.raises(kdrt.InvalidArgumentError):
            scene.light(5)
        with pytest.raises(kdrt.InvalidArgumentError):
            scene.add_light(type=42)
        with pytest.raises(kdrt.InvalidArgumentError):  # no material 0 for emissive triangles
            scene.add_light(type="triangles", material=0)
    default = kdrt.Light()
    assert tuple(default.color) == (1, 1, 1) and tuple(default.attenuation) == (1, 0, 0)


def test_from_arrays_with_lights():
    lights = [kdrt.Light(position=(0, 0, 5)), {"type": "point", "intensity": 2}]
    with kdrt.Scene.from_arrays(QUAD_V, QUAD_F, lights=lights) as scene:
        assert scene.info.light_count == 2
        assert scene.light(1).intensity == 2


def test_borrowed_arrays_are_views_that_keep_the_scene_alive():
    v, f = icosphere(1)
    scene = kdrt.Scene.from_arrays(v, f)
    pos, idx = scene.positions, scene.indices
    assert pos.dtype == np.float32 and pos.shape == v.shape
    assert idx.dtype == np.uint32 and idx.shape == f.shape
    np.testing.assert_array_equal(pos, v)
    np.testing.assert_array_equal(idx, f)
    assert not pos.flags.writeable
    # the same memory each time: a view, not a copy
    assert scene.positions.ctypes.data == pos.ctypes.data
    with pytest.raises(kdrt.InvalidStateError, match="borrowed"):
        scene.add_mesh(v, f)
    scene.close()
    gc.collect()
    np.testing.assert_array_equal(pos, v)  # still valid: the view holds a reference
    np.testing.assert_array_equal(idx[5], f[5])
    with pytest.raises(kdrt.InvalidStateError, match="closed"):
        scene.positions
    del pos, idx


def test_add_mesh_after_views_are_gone():
    with kdrt.Scene.from_arrays(QUAD_V, QUAD_F) as scene:
        p = scene.positions
        del p
        gc.collect()
        scene.add_mesh(QUAD_V, QUAD_F)
        assert scene.info.triangle_count == 4


def test_share():
    scene = kdrt.Scene.from_arrays(QUAD_V, QUAD_F)
    other = scene.share()
    scene.close()
    assert other.info.triangle_count == 2
    other.close()


def test_closed_scene_raises():
    scene = kdrt.Scene.create()
    scene.close()
    scene.close()  # idempotent
    with pytest.raises(kdrt.InvalidStateError, match="closed"):
        scene.info
    with pytest.raises(TypeError):
        kdrt.Scene(None)


# ------------------------------------------------------------------------------------------
# OBJ files
# ------------------------------------------------------------------------------------------
def test_load_obj(tmp_path):
    p = tmp_path / "quad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1 4//1\n")
    with kdrt.Scene.load(p) as scene:
        assert scene.info.triangle_count == 2
        assert scene.info.normal_count >= 1
        assert scene.warnings == []
    with kdrt.Scene.load(str(p), ignore_normals=True, ignore_texcoords=True,
                         ignore_mtl=True) as scene:
        assert scene.info.normal_count == 0


def test_load_warnings_callback(tmp_path):
    p = tmp_path / "warn.obj"
    p.write_text("mtllib missing.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl red\nf 1 2 3\n")
    seen = []
    with kdrt.Scene.load(p, warnings=seen.append) as scene:
        assert scene.info.triangle_count == 1
        assert len(seen) >= 1 and "missing.mtl" in " ".join(seen)
        assert scene.warnings == seen
        assert scene.info.warning_count == len(seen)


def test_warning_callback_exception_propagates(tmp_path):
    p = tmp_path / "warn.obj"
    p.write_text("mtllib missing.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")

    def boom(message):
        raise RuntimeError("from the callback: " + message)

    with pytest.raises(RuntimeError, match="from the callback"):
        kdrt.Scene.load(p, warnings=boom)


def test_load_missing_file(tmp_path):
    with pytest.raises(kdrt.KdrtIOError) as info:
        kdrt.Scene.load(tmp_path / "nope.obj")
    assert isinstance(info.value, OSError)
    assert "nope.obj" in str(info.value)


def test_load_malformed_obj(tmp_path):
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    with pytest.raises(kdrt.ParseError) as info:
        kdrt.Scene.load(p)
    assert "bad.obj:4" in str(info.value)
    assert info.value.status == -4
    p.write_text("v 0 zero 0\n")
    with pytest.raises(kdrt.ParseError, match="bad.obj:1"):
        kdrt.Scene.load(p)


def test_load_mtl(tmp_path):
    (tmp_path / "m.mtl").write_text("newmtl shiny\nKd 0.1 0.2 0.3\nNs 77\nillum 3\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"
                                    "usemtl shiny\nf 1 2 3\n")
    with kdrt.Scene.load(tmp_path / "m.obj") as scene:
        m = scene.material(0)
        assert m.name == "shiny" and m.shininess == 77 and m.illum == 3
        assert tuple(m.diffuse) == pytest.approx((0.1, 0.2, 0.3))
        assert scene.triangle(0)[1] == 0


def test_shared_scene_cornell_box():
    with kdrt.Scene.load(scene_path("cornell-box/CornellBox-Original.obj")) as scene:
        info = scene.info
        assert info.triangle_count == 36
        assert info.material_count == 8
        assert any(max(m.emission) > 0 for m in scene.materials)


def test_shared_scene_bunny_arrays():
    with kdrt.Scene.load(scene_path("stanford-bunny.obj")) as scene:
        pos = scene.positions
        assert pos.shape == (35947, 3)
        assert scene.indices.shape == (69451, 3)
        assert pos.min(axis=0) == pytest.approx([-0.0947, 0.0330, -0.0619], abs=1e-4)
        assert int(scene.indices.max()) < len(pos)
