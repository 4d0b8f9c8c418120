"""Tree: build options and progress, statistics, numpy ray queries against a brute force."""
import gc
import threading

import numpy as np
import pytest

import kdrt
from conftest import scene_path
from meshes import brute_force, icosphere, random_rays, triangle_soup


@pytest.fixture(scope="module")
def soup():
    v, f = triangle_soup(300)
    sphere_v, sphere_f = icosphere(2, radius=0.6)
    v = np.concatenate([v, sphere_v])
    f = np.concatenate([f, sphere_f + len(triangle_soup(300)[0])])
    scene = kdrt.Scene.from_arrays(v, f)
    tree = kdrt.Tree.build(scene, threads=2)
    scene.close()
    yield v, f, tree
    tree.close()


def test_build_and_stats():
    v, f = icosphere(2)
    with kdrt.Scene.from_arrays(v, f) as scene, kdrt.Tree.build(scene) as tree:
        st = tree.stats
        assert st.node_count == 2 * st.leaf_count - 1
        assert st.triangle_refs >= len(f)
        assert st.max_depth > 0 and st.bytes > 0 and st.sah_cost > 0
        assert st.build_seconds >= 0
        assert "nodes" in repr(tree)
        assert st.to_dict()["leaf_count"] == st.leaf_count
        # the scene is frozen once indexed
        with pytest.raises(kdrt.InvalidStateError, match="frozen"):
            scene.add_mesh(v, f)
    assert tree.closed and "closed" in repr(tree)


def test_build_options():
    v, f = triangle_soup(200)
    with kdrt.Scene.from_arrays(v, f) as scene:
        with kdrt.Tree.build(scene, max_depth=1) as shallow:
            assert shallow.stats.max_depth <= 1
        with kdrt.Tree.build(scene, min_leaf_size=1000) as one_leaf:
            assert one_leaf.stats.leaf_count == 1
        with kdrt.Tree.build(scene, cost_traversal=1.0, cost_intersect=1.5, empty_bonus=0.2,
                             threads=1) as t1, kdrt.Tree.build(scene, cost_traversal=1.0,
                                                               cost_intersect=1.5,
                                                               empty_bonus=0.2,
                                                               threads=2) as t2:
            # deterministic for any thread count
            a, b = t1.stats.to_dict(), t2.stats.to_dict()
            a.pop("build_seconds"), b.pop("build_seconds")
            assert a == b
        with pytest.raises(TypeError, match="unexpected option"):
            kdrt.Tree.build(scene, max_dpeth=3)
        with pytest.raises(kdrt.InvalidArgumentError):
            kdrt.Tree.build(scene, empty_bonus=1.5)
    with pytest.raises(TypeError):
        kdrt.Tree.build("scene.obj")


def test_progress_and_cancel():
    v, f = triangle_soup(2000)
    with kdrt.Scene.from_arrays(v, f) as scene:
        seen = []
        lock = threading.Lock()

        def progress(fraction):
            with lock:
                seen.append(fraction)
            return False

        with kdrt.Tree.build(scene, progress=progress):
            pass
        assert seen and all(0 <= x <= 1 for x in seen)
        with pytest.raises(kdrt.CancelledError) as info:
            kdrt.Tree.build(scene, progress=lambda fraction: True)
        assert info.value.status == -8

        def boom(fraction):
            raise KeyError("from progress")

        with pytest.raises(KeyError, match="from progress"):
            kdrt.Tree.build(scene, progress=boom)
        # the scene is still usable after cancelled builds
        with kdrt.Tree.build(scene) as tree:
            assert tree.stats.leaf_count > 0


def test_tree_keeps_its_scene_alive():
    v, f = icosphere(1)
    scene = kdrt.Scene.from_arrays(v, f)
    tree = kdrt.Tree.build(scene)
    scene.close()
    gc.collect()
    s = tree.scene
    assert s.info.triangle_count == len(f)
    assert tree.scene is s
    tree.close()
    assert s.info.triangle_count == len(f)  # Tree.scene holds its own reference
    s.close()


def test_share():
    v, f = icosphere(1)
    with kdrt.Scene.from_arrays(v, f) as scene:
        tree = kdrt.Tree.build(scene)
    other = tree.share()
    tree.close()
    assert other.intersect_one((0, 0, 5), (0, 0, -1)).prim >= 0
    other.close()


def check_against_brute_force(tree, v, f, o, d, tnear=0.0, tfar=np.inf):
    hits = tree.intersect(o, d, tnear, tfar)
    assert hits.t.dtype == np.float32 and hits.prim.dtype == np.int32
    assert hits.u.dtype == np.float32 and hits.v.dtype == np.float32
    tn = np.asarray(tnear, np.float64)
    tf = np.asarray(tfar, np.float64)
    tn = tn[:, None] if tn.ndim else tn
    tf = tf[:, None] if tf.ndim else tf
    strict = brute_force(o, d, v, f, tn, tf, slack=-1e-5)
    loose_t, _, _, _, loose_tri = brute_force(o, d, v, f, tn, tf, slack=1e-5)
    rows = np.arange(len(o))
    miss = hits.prim < 0
    # a miss: nothing in the shrunken triangles either, and the miss convention holds
    assert np.all(~np.isfinite(strict[0][miss])), "kdrt misses rays the brute force hits"
    assert np.all(np.isinf(hits.t[miss]))
    hit = ~miss
    # a hit: the triangle reported is hit at (about) t, and nothing is clearly closer
    p = hits.prim[hit]
    t_prim = loose_tri[rows[hit], p]
    assert np.all(np.isfinite(t_prim)), "kdrt reports a triangle the ray does not hit"
    tol = 1e-4 * np.maximum(1.0, np.abs(t_prim))
    assert np.all(np.abs(hits.t[hit] - t_prim) <= tol)
    assert np.all(hits.t[hit] <= loose_t[hit] + tol), "a closer triangle was missed"
    # same triangle as the brute force, or a tie in t
    same = p == strict[1][hit]
    tie = np.abs(hits.t[hit] - strict[0][hit]) <= tol
    assert np.all(same | tie | ~np.isfinite(strict[0][hit]))
    # barycentrics agree where the triangles agree
    sel = same & np.isfinite(strict[0][hit])
    np.testing.assert_allclose(hits.u[hit][sel], strict[2][hit][sel], atol=1e-4)
    np.testing.assert_allclose(hits.v[hit][sel], strict[3][hit][sel], atol=1e-4)
    return hits


def test_intersect_matches_brute_force(soup):
    v, f, tree = soup
    o, d = random_rays(2000)
    hits = check_against_brute_force(tree, v, f, o, d)
    assert 0.2 < np.mean(hits.prim >= 0) < 1.0  # a meaningful mix of hits and misses


def test_intersect_with_ray_intervals(soup):
    v, f, tree = soup
    o, d = random_rays(2000, seed=5)
    rng = np.random.default_rng(7)
    tnear = rng.uniform(0, 0.5, len(o)).astype(np.float32)
    tfar = (tnear + rng.uniform(0, 1.5, len(o))).astype(np.float32)
    check_against_brute_force(tree, v, f, o, d, tnear, tfar)
    check_against_brute_force(tree, v, f, o, d, 0.3, 0.9)
    # occlusion agrees with closest hits on the same intervals
    hits = tree.intersect(o, d, tnear, tfar)
    occ = tree.occluded(o, d, tnear, tfar)
    assert occ.dtype == np.bool_
    np.testing.assert_array_equal(occ, hits.prim >= 0)


def test_results_do_not_depend_on_threads(soup):
    _, _, tree = soup
    o, d = random_rays(5000, seed=9)
    a = tree.intersect(o, d, threads=1)
    b = tree.intersect(o, d, threads=2)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(tree.occluded(o, d, threads=1), tree.occluded(o, d))


def test_single_ray_queries_agree_with_batch(soup):
    _, _, tree = soup
    o, d = random_rays(50, seed=11)
    hits = tree.intersect(o, d)
    occ = tree.occluded(o, d)
    for i in range(len(o)):
        h = tree.intersect_one(o[i], d[i])
        assert h.prim == hits.prim[i]
        assert h.t == hits.t[i] and h.u == hits.u[i] and h.v == hits.v[i]
        assert tree.occluded_one(o[i], d[i]) == occ[i]
    miss = tree.intersect_one((5, 5, 5), (1, 0, 0))
    assert miss.prim == -1 and miss.t == np.inf
    assert not tree.occluded_one((0, 0, 5), (0, 0, -1), tfar=1e-3)


def test_empty_batch_and_gil_release(soup):
    _, _, tree = soup
    e = np.empty((0, 3), np.float32)
    hits = tree.intersect(e, e)
    assert all(len(x) == 0 for x in hits)
    assert len(tree.occluded(e, e)) == 0
    # concurrent queries from Python threads give the same answers
    o, d = random_rays(20000, seed=3)
    ref = tree.intersect(o, d, threads=1).prim
    out = [None] * 4

    def work(i):
        out[i] = tree.intersect(o, d, threads=1).prim

    ts = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    for r in out:
        np.testing.assert_array_equal(r, ref)


def test_inputs_are_not_copied(soup):
    """The C call reads the caller's memory: a view changed in place changes the answer."""
    _, _, tree = soup
    o = np.array([[0, 0, 5], [5, 5, 5]], np.float32)
    d = np.array([[0, 0, -1], [0, 0, -1]], np.float32)
    assert list(tree.intersect(o, d).prim >= 0) == [True, False]
    o[1] = o[0]
    assert list(tree.intersect(o, d).prim >= 0) == [True, True]


@pytest.mark.parametrize("bad,exc,match", [
    (np.zeros((4, 3), np.float64), TypeError, "float32"),
    (np.zeros((4, 3), np.int32), TypeError, "float32"),
    ([[0, 0, 0]] * 4, TypeError, "ndarray"),
    (np.zeros((4, 2), np.float32), ValueError, r"\(N, 3\)"),
    (np.zeros((12,), np.float32), ValueError, r"\(N, 3\)"),
    (np.zeros((4, 3, 1), np.float32), ValueError, r"\(N, 3\)"),
    (np.zeros((4, 6), np.float32)[:, ::2], ValueError, "C-contiguous"),
    (np.zeros((5, 3), np.float32), ValueError, "differ in shape"),
])
def test_bad_ray_arrays(soup, bad, exc, match):
    _, _, tree = soup
    good = np.zeros((4, 3), np.float32)
    with pytest.raises(exc, match=match):
        tree.intersect(bad, good)
    with pytest.raises(exc, match=match):
        tree.occluded(good, bad)


def test_bad_interval_arrays(soup):
    _, _, tree = soup
    o = np.zeros((4, 3), np.float32)
    d = np.ones((4, 3), np.float32)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        tree.intersect(o, d, tnear=np.zeros(3, np.float32))
    with pytest.raises(TypeError, match="float32"):
        tree.intersect(o, d, tfar=np.ones(4))
    with pytest.raises(TypeError, match="number"):
        tree.occluded(o, d, tnear="zero")
    with pytest.raises(ValueError, match="3 components"):
        tree.intersect_one((0, 0), (1, 0, 0))


def test_nan_rays_miss(soup):
    _, _, tree = soup
    o = np.array([[np.nan, 0, 5], [0, 0, 5]], np.float32)
    d = np.array([[0, 0, -1], [0, 0, 0]], np.float32)
    hits = tree.intersect(o, d)
    assert list(hits.prim) == [-1, -1]


def test_closed_tree_raises(soup):
    v, f, _ = soup
    with kdrt.Scene.from_arrays(v, f) as scene:
        tree = kdrt.Tree.build(scene)
    tree.close()
    with pytest.raises(kdrt.InvalidStateError, match="closed"):
        tree.intersect(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))
    with pytest.raises(TypeError):
        kdrt.Tree(None)


def test_shared_scene_teapot_against_brute_force():
    with kdrt.Scene.load(scene_path("teapot.obj")) as scene:
        tree = kdrt.Tree.build(scene)
        v = np.array(scene.positions)
        f = np.array(scene.indices, dtype=np.int64)
    with tree:
        rng = np.random.default_rng(4)
        o = rng.normal(size=(400, 3)) * 8
        target = rng.uniform([-3, 0, -2], [3.4, 3.1, 2], (400, 3))
        o, d = o.astype(np.float32), (target - o).astype(np.float32)
        hits = check_against_brute_force(tree, v, f, o, d)
        assert np.mean(hits.prim >= 0) > 0.3
