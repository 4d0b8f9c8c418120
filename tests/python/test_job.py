"""Progressive render jobs: kdrt.Job, JobOptions, Progress, JobStats (kdrt_job_* in kdrt.h)."""
import faulthandler
import gc
import threading

import numpy as np
import pytest

import kdrt
from meshes import icosphere
from test_memory import LIMIT, growth, pytestmark as linux_only

W, H = 67, 45  # not multiples of the grid spacing: the last column and row are extra


@pytest.fixture(scope="module")
def tree():
    v, f = icosphere(3)
    materials = [kdrt.Material(diffuse=(0.9, 0.3, 0.2), specular=(0.5, 0.5, 0.5),
                               shininess=40, reflectivity=0.3)]
    lights = [kdrt.Light("point", position=(2, 3, 4), intensity=1.0)]
    with kdrt.Scene.from_arrays(v, f, materials=materials, material=0, lights=lights) as scene:
        t = kdrt.Tree.build(scene)
    yield t
    t.close()


@pytest.fixture
def cam():
    c = kdrt.Camera(eye=(0.3, 0.5, 3.5), look_at=(0, 0, 0), fov=40, width=W, height=H)
    yield c
    c.close()


@pytest.fixture(autouse=True)
def no_hang():
    # A deadlock between a worker thread's callback and the caller would hang the suite; dump
    # every thread's stack and exit instead.
    faulthandler.dump_traceback_later(120, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


def run(tree, cam, **fields):
    """(Progress reports, wait() result, final image, stats) of one job."""
    seen = []
    with kdrt.Job(tree, cam, seen.append, threads=2, **fields) as job:
        done = job.wait()
        return seen, done, job.image(), job.stats


def test_levels_coarse_to_fine(tree, cam):
    seen, done, image, stats = run(tree, cam)
    assert done is True
    assert [p.spacing for p in seen] == [32, 16, 8, 4, 2, 1]
    assert [p.level for p in seen] == list(range(6))
    assert [p.final for p in seen] == [False] * 5 + [True]
    assert all(p.frame == 1 and (p.width, p.height) == (W, H) for p in seen)
    traced = [p.pixels_traced for p in seen]
    assert all(a < b for a, b in zip(traced, traced[1:]))
    assert traced[-1] == W * H
    # the coarsest grid: every 32nd column and row plus the last ones
    assert traced[0] == len(set(range(0, W, 32)) | {W - 1}) * len(set(range(0, H, 32)) | {H - 1})
    rays = [p.rays for p in seen]
    assert all(a <= b for a, b in zip(rays, rays[1:])) and rays[0] >= traced[0]
    assert all(a <= b for a, b in zip([p.seconds for p in seen], [p.seconds for p in seen][1:]))
    assert all(p.balance >= 1.0 for p in seen)
    for p in seen:
        assert p.image.shape == (H, W, 3) and p.image.dtype == np.float32
        assert np.isfinite(p.image).all()
    assert np.array_equal(seen[-1].image, image)
    # the reports are copies: an early level differs from the final image
    assert not np.array_equal(seen[0].image, image)
    assert "spacing=32" in repr(seen[0])

    assert stats.state == "finished" and stats.status == 0 and stats.frame == 1
    assert stats.threads == 2 and stats.pixels_traced == W * H
    assert [lv.spacing for lv in stats.levels] == [32, 16, 8, 4, 2, 1]
    assert stats.level_count == 6
    assert sum(lv.pixels for lv in stats.levels) == W * H
    assert stats.levels[0].predicted == 0.0
    assert stats.render.primary_rays == W * H and stats.render.shadow_rays > 0
    d = stats.to_dict()
    assert d["levels"][5]["spacing"] == 1 and d["render"]["primary_rays"] == W * H
    assert "finished" in repr(stats)


def test_final_image_is_render(tree, cam):
    ref = kdrt.render(tree, cam, threads=2)
    for fields in ({}, {"interpolation": "thesis"}, {"grid_spacing": 1},
                   {"grid_spacing": 4, "pieces_per_thread": 5}, {"interpolation": 1}):
        seen, done, image, _ = run(tree, cam, **fields)
        assert done
        assert np.array_equal(image, ref), fields
        assert np.array_equal(seen[-1].image, ref), fields
    seen, _, _, _ = run(tree, cam, grid_spacing=1)
    assert [p.spacing for p in seen] == [1]


def test_interpolation_changes_the_previews(tree, cam):
    a, _, _, _ = run(tree, cam, interpolation="bilinear")
    b, _, _, _ = run(tree, cam, interpolation="thesis")
    assert not np.array_equal(a[0].image, b[0].image)
    assert np.array_equal(a[-1].image, b[-1].image)


def test_adaptive_aa_pass(tree, cam):
    ref = kdrt.render(tree, cam, threads=2, aa_mode="adaptive")
    seen, done, image, stats = run(tree, cam, aa_mode="adaptive")
    assert done
    assert [p.spacing for p in seen] == [32, 16, 8, 4, 2, 1, 0]
    assert seen[-1].final and not seen[-2].final
    assert np.array_equal(image, ref)
    assert stats.render.supersample_rays > 0


def test_options_object(tree, cam):
    o = kdrt.JobOptions()
    assert (o.grid_spacing, o.interpolation, o.pieces_per_thread) == (32, 0, 4)
    assert o.render.max_depth == kdrt.RenderOptions().max_depth
    o = kdrt.JobOptions(render=kdrt.RenderOptions(max_depth=1), grid_spacing=8,
                        interpolation="thesis", threads=2, shadows=False)
    assert (o.grid_spacing, o.interpolation, o.render.max_depth, o.render.shadows) == (8, 1, 1, 0)
    c = o.copy()
    c.grid_spacing = 2
    assert o.grid_spacing == 8
    ref = kdrt.render(tree, cam, max_depth=1, shadows=False, threads=2)
    with kdrt.Job(tree, cam, options=o) as job:
        assert job.wait()
        assert np.array_equal(job.image(), ref)
        assert job.options.grid_spacing == 8
    # RenderOptions plus keyword job fields
    with kdrt.Job.start(tree, cam, options=kdrt.RenderOptions(max_depth=1, shadows=False,
                                                              threads=2),
                        grid_spacing=16) as job:
        assert job.wait() and np.array_equal(job.image(), ref)
        assert job.stats.levels[0].spacing == 16


def test_callback_returning_true_cancels(tree, cam):
    seen = []

    def cb(p):
        seen.append(p)
        return p.level == 1

    with kdrt.Job(tree, cam, cb, threads=2) as job:
        assert job.wait() is False
        assert [p.level for p in seen] == [0, 1]
        st = job.stats
        assert st.state == "cancelled" and st.status == kdrt._lib.ERR_CANCELLED
        assert not job.running
        # the last reported image stays whole and readable
        assert np.array_equal(job.image(), seen[-1].image)
        assert job.wait() is False  # the same frame


def test_cancel_from_callback_and_caller(tree, cam):
    holder = []

    ready = threading.Event()  # the job starts before Job() returns: wait for holder

    def cb(p):
        ready.wait(60)
        if holder:
            holder[0].cancel()

    job = kdrt.Job(tree, cam, cb, threads=2)
    holder.append(job)
    ready.set()
    assert job.wait() is False
    assert job.stats.level_count == 1
    holder.clear()
    job.restart()
    job.cancel()  # may come after the frame finished: either outcome is correct
    assert job.wait() in (True, False)
    job.close()


def test_restart_new_frame(tree, cam):
    seen = []
    with kdrt.Job(tree, cam, seen.append, threads=2) as job:
        assert job.wait()
        moved = kdrt.Camera(eye=(-1, 1, 3), look_at=(0, 0, 0), fov=50, width=40, height=30)
        job.restart(moved)
        assert job.wait()
        assert job.stats.frame == 2
        frame2 = [p for p in seen if p.frame == 2]
        assert [p.level for p in frame2] == list(range(6)) and frame2[-1].final
        assert (frame2[0].width, frame2[0].height) == (40, 30)
        img = job.image()
        assert img.shape == (30, 40, 3)
        assert np.array_equal(img, kdrt.render(tree, moved, threads=2))
        # options only: the camera stays; keywords change just those fields
        job.restart(grid_spacing=8)
        assert job.wait()
        assert [p.spacing for p in seen if p.frame == 3] == [8, 4, 2, 1]
        assert job.options.grid_spacing == 8 and job.options.render.threads == 2
        assert np.array_equal(job.image(), img)
        job.restart()
        assert job.wait() and job.stats.frame == 4
        assert [p.spacing for p in seen if p.frame == 4] == [8, 4, 2, 1]
        # restarting a running frame cancels it and starts the next
        job.restart(cam, grid_spacing=32)
        job.restart(cam)
        assert job.wait()
        assert job.stats.frame == 6
        assert np.array_equal(job.image(), kdrt.render(tree, cam, threads=2))
        with pytest.raises(ValueError, match="thread count"):
            job.restart(threads=3)
        with pytest.raises(TypeError, match="Camera"):
            job.restart("camera")
        with pytest.raises(kdrt.InvalidArgumentError, match="grid_spacing"):
            job.restart(grid_spacing=3)
        assert job.stats.frame == 6 and not job.running
        moved.close()


def test_callback_exception_propagates(tree, cam):
    calls = []
    raised = threading.Event()

    def cb(p):
        calls.append(p.level)
        if p.level == 2:
            raised.set()
            raise KeyError("boom at level 2")

    with kdrt.Job(tree, cam, cb, threads=2) as job:
        with pytest.raises(KeyError, match="boom"):
            job.wait()
        assert calls == [0, 1, 2]  # the frame was cancelled: no further callbacks
        assert job.stats.state == "cancelled"
        assert job.wait() is False  # raised once
        job.restart()
        with pytest.raises(KeyError):
            job.wait()
        assert job.stats.frame == 2
        # a pending exception of the stopped frame is raised by restart(), which starts nothing
        raised.clear()
        job.restart()
        raised.wait(60)
        with pytest.raises(KeyError):
            job.restart()
        assert job.stats.frame == 3 and job.stats.state == "cancelled"
        calls.clear()
        job.restart(grid_spacing=4)  # spacings 4, 2, 1: level 2 is the final one
        with pytest.raises(KeyError):
            job.wait()
        assert calls == [0, 1, 2] and job.stats.frame == 4
    # the same guard as Tree.build's progress callback
    v, f = icosphere(2)
    with kdrt.Scene.from_arrays(v, f) as s, pytest.raises(ZeroDivisionError):
        kdrt.Tree.build(s, progress=lambda fraction: 1 / 0)


def test_in_callback_rules(tree, cam):
    results = {}
    holder = []

    ready = threading.Event()

    def cb(p):
        ready.wait(60)
        job = holder[0]
        if p.level == 0:
            for name, fn in (("wait", job.wait), ("restart", job.restart), ("close", job.close)):
                try:
                    fn()
                    results[name] = "no error"
                except kdrt.InvalidStateError as e:
                    results[name] = str(e)
            results["image"] = np.array_equal(job.image(), p.image)
            results["stats"] = job.stats.level_count
            results["running"] = job.running

    job = kdrt.Job(tree, cam, cb, threads=2)
    holder.append(job)
    ready.set()
    assert job.wait()
    holder.clear()
    assert "callback" in results["wait"] and "callback" in results["restart"]
    assert "callback" in results["close"]
    assert results["image"] is True and results["stats"] == 1 and results["running"] is True
    assert not job.closed
    job.close()
    assert job.closed and "closed" in repr(job)


def test_idle_and_running_state(tree, cam):
    gate, entered = threading.Event(), threading.Event()

    def cb(p):
        entered.set()
        gate.wait(60)

    with kdrt.Job(tree, cam, cb, threads=2) as job:
        entered.wait(60)
        # the callback holds the frame at its first report: the job is deterministically running
        assert job.running and "running" in repr(job)
        with pytest.raises(kdrt.InvalidStateError, match="running"):
            job.image()
        with pytest.raises(kdrt.InvalidStateError, match="running"):
            job.stats
        gate.set()
        assert job.wait()
        assert not job.running and "idle" in repr(job)


def test_no_callback(tree, cam):
    with kdrt.Job(tree, cam, threads=2) as job:
        assert job.wait()
        assert np.array_equal(job.image(), kdrt.render(tree, cam, threads=2))
    seen = []
    with kdrt.Job(tree, cam, seen.append, images=False, threads=2) as job:
        assert job.wait()
    assert seen and all(p.image is None for p in seen)


def test_close_while_callbacks_run(tree, cam):
    big = kdrt.Camera(eye=(0.3, 0.5, 3.5), fov=40, width=160, height=120)
    inside = threading.Event()
    calls = []

    def slow(p):
        calls.append(p.level)
        inside.set()
        threading.Event().wait(0.02)  # holds the worker in Python, wanting the GIL back

    for _ in range(5):
        inside.clear()
        job = kdrt.Job(tree, big, slow, threads=2)
        inside.wait(60)
        job.close()  # must wait for the callback without deadlocking on the GIL
        assert job.closed
        with pytest.raises(kdrt.InvalidStateError, match="closed"):
            job.wait()
        with pytest.raises(kdrt.InvalidStateError, match="closed"):
            job.image()
        job.close()  # twice is fine
    # dropped without close while running: __del__ destroys it
    inside.clear()
    job = kdrt.Job(tree, big, slow, threads=2)
    inside.wait(60)
    del job
    gc.collect()
    # closed right after the start, before any report
    for _ in range(20):
        kdrt.Job(tree, big, slow, threads=2).close()
    big.close()


def test_close_from_another_thread_while_waiting(tree, cam):
    gate = threading.Event()

    def cb(p):
        gate.set()
        return False

    job = kdrt.Job(tree, cam, cb, threads=2, grid_spacing=1)
    gate.wait(60)
    assert job.wait() is True  # the single level finished
    t = threading.Thread(target=job.close)
    t.start()
    t.join(60)
    assert not t.is_alive() and job.closed


def test_wrong_arguments(tree, cam):
    with pytest.raises(TypeError, match="Tree"):
        kdrt.Job("tree", cam)
    with pytest.raises(TypeError, match="Camera"):
        kdrt.Job(tree, (0, 0, 1))
    with pytest.raises(TypeError, match="callable"):
        kdrt.Job(tree, cam, callback=42)
    with pytest.raises(TypeError, match="no field"):
        kdrt.Job(tree, cam, spacing=4)
    with pytest.raises(TypeError, match="options"):
        kdrt.Job(tree, cam, options={"grid_spacing": 4})
    with pytest.raises(ValueError, match="interpolation"):
        kdrt.Job(tree, cam, interpolation="cubic")
    for bad, word in (({"grid_spacing": 3}, "grid_spacing"), ({"grid_spacing": 0}, "grid_spacing"),
                      ({"grid_spacing": 2048}, "grid_spacing"),
                      ({"interpolation": 7}, "interpolation"),
                      ({"pieces_per_thread": 0}, "pieces_per_thread"),
                      ({"pieces_per_thread": 65}, "pieces_per_thread"),
                      ({"threads": -1}, "threads"), ({"max_depth": 100}, "max_depth")):
        with pytest.raises(kdrt.InvalidArgumentError, match=word):
            kdrt.Job(tree, cam, **bad)
    closed_cam = kdrt.Camera()
    closed_cam.close()
    with pytest.raises(kdrt.InvalidStateError, match="closed"):
        kdrt.Job(tree, closed_cam)
    v, f = icosphere(0)
    with kdrt.Scene.from_arrays(v, f) as s:
        t = kdrt.Tree.build(s)
    t.close()
    with pytest.raises(kdrt.InvalidStateError, match="closed"):
        kdrt.Job(t, cam)


@linux_only
def test_job_cycles_do_not_leak(tree):
    small = kdrt.Camera(eye=(0, 0, 3), width=24, height=16)
    seen = []

    def cycle():
        with kdrt.Job(tree, small, seen.append, threads=2, grid_spacing=8) as job:
            job.wait()
            job.image()
            job.stats
        job = kdrt.Job(tree, small, lambda p: True, threads=1)  # cancelled, dropped unclosed
        job.wait()
        del job
        del seen[:]

    assert growth(cycle, warmup=50, count=300) < LIMIT
    small.close()


def test_readme_job_example(tree, cam, capsys):
    import os
    import re
    from conftest import SOURCE_ROOT
    with open(os.path.join(SOURCE_ROOT, "bindings", "python", "README.md")) as f:
        blocks = re.findall(r"```python\n(.*?)```", f.read(), re.S)
    code = [b for b in blocks if "kdrt.Job(" in b]
    assert code, "README.md has no Job example"
    ref = kdrt.render(tree, cam)  # before the example orbits the (shared) camera
    ns = {"kdrt": kdrt, "tree": tree, "camera": cam.share()}
    exec(compile(code[0], "README.md", "exec"), ns)
    assert np.array_equal(ns["image"], ref)
    assert ns["job"].closed and capsys.readouterr().out.count("True") == 2
    ns["camera"].close()
