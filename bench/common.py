"""Shared pieces of the benchmark scripts: finding the library and the scenes, the scene set-ups
(the same floor, light and camera as tests/bench/bench_render.c), and summary statistics.

The scripts import the ctypes bindings from bindings/python; the library is the release build
that bench/run.py makes (build-bench/lib/libkdrt.so) unless KDRT_LIBRARY says otherwise."""

import os
import statistics
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BUILD = os.environ.get("KDRT_BENCH_BUILD", os.path.join(ROOT, "build-bench"))
SCENES = os.environ.get("KDRT_SCENES", os.path.join(os.path.dirname(ROOT), "shared", "scenes"))

SCENE_FILES = {
    "bunny": "stanford-bunny.obj",
    "dragon": "dragon.obj",
    "dragon-400k": "dragon-400k.obj.gz",
    "dragon-1600k": "dragon-1600k.obj.gz",
    "showcase": "showcase/showcase.obj.gz",
    "sibenik": "sibenik/sibenik.obj",
    "sponza": "sponza-dabrovic.obj.gz",
    "armadillo": "armadillo.obj",
}


def scene_path(name):
    return os.path.join(SCENES, SCENE_FILES.get(name, name))


def import_kdrt():
    """Import the bindings against the benchmark build of the library."""
    os.environ.setdefault("KDRT_LIBRARY", os.path.join(BUILD, "lib", "libkdrt.so"))
    sys.path.insert(0, os.path.join(ROOT, "bindings", "python"))
    import kdrt  # noqa: E402

    return kdrt


def setup_scene(kdrt, name, camera_bounds=None, size=512):
    """Load a scene and dress it as bench_render.c does: objects without materials stand on a
    mirror floor (reflectivity 0.5) under one point light above and in front; the showcase room
    gets the point light under its ceiling instead of its emissive panel (one light, as issue 5
    asks: the panel's emission is set to 0, since emissive triangles are area lights whatever
    other lights a scene has). The camera looks at the
    object from the front-right-above and is fitted to camera_bounds (the object's own box when
    None, before the floor is added); in the showcase it stands inside the room.
    Returns (scene, camera, description)."""
    scene = kdrt.Scene.load(scene_path(name))
    info = scene.info
    lo, hi = list(info.bounds_min), list(info.bounds_max)
    c = [0.5 * (lo[i] + hi[i]) for i in range(3)]
    ext = max(hi[i] - lo[i] for i in range(3))
    room = name == "showcase"
    desc = {"scene": name, "file": SCENE_FILES.get(name, name), "triangles": info.triangle_count,
            "bounds": [lo, hi]}
    if info.material_count == 0:
        mi = scene.add_material(name="mirror-floor", illum=3, diffuse=(0.4, 0.4, 0.4),
                                specular=(0.5, 0.5, 0.5), reflectivity=0.5)
        y, r = lo[1], ext
        floor = [[c[0] - r, y, c[2] + r], [c[0] + r, y, c[2] + r], [c[0] + r, y, c[2] - r],
                 [c[0] - r, y, c[2] - r]]
        scene.add_mesh(floor, [[0, 1, 2], [0, 2, 3]], material=mi)
        desc["floor"] = "mirror, reflectivity 0.5"
    if room:
        light = (1.0, hi[1] - 0.5, 2.0)
        for i, m in enumerate(scene.materials):
            if max(m.emission) > 0:
                m.emission = (0.0, 0.0, 0.0)
                scene.set_material(i, m)
    else:
        light = (c[0] + 0.6 * ext, hi[1] + 0.8 * ext, c[2] + 0.9 * ext)
    scene.add_light(type="point", position=light)
    desc["light"] = "point at (%.3g, %.3g, %.3g)" % light
    if room:
        camera = kdrt.Camera(eye=(0.0, 0.55 * hi[1], 0.95 * hi[2]), look_at=(0.0, 0.3 * hi[1], 0.0),
                             up=(0, 1, 0), fov=60, width=size, height=size)
        desc["camera"] = "inside the room, fov 60"
    else:
        camera = kdrt.Camera(eye=(c[0] + 0.3, c[1] + 0.35, c[2] + 1.0), look_at=c, up=(0, 1, 0),
                             fov=45, width=size, height=size)
        b = camera_bounds or (lo, hi)
        camera.fit(b[0], b[1])
        desc["camera"] = "fitted to the box " + (camera_bounds_name(camera_bounds)
                                                 if camera_bounds else "of the object")
    return scene, camera, desc


def camera_bounds_name(b):
    return "(%s)-(%s)" % (" ".join("%.3g" % v for v in b[0]), " ".join("%.3g" % v for v in b[1]))


def summary(samples):
    """Median, min, max, quartiles and count of a list of numbers (None for an empty list)."""
    xs = sorted(float(x) for x in samples)
    if not xs:
        return None
    n = len(xs)
    if n >= 4:
        q = statistics.quantiles(xs, n=4, method="inclusive")
        q1, q3 = q[0], q[2]
    else:
        q1, q3 = xs[0], xs[-1]
    return {"median": statistics.median(xs), "min": xs[0], "max": xs[-1], "q1": q1, "q3": q3,
            "n": n}


# ------------------------------------------------------------------------------------------
# Progressive render jobs (kdrt_job_*): the Python bindings do not wrap them yet, so this is a
# small ctypes layer of our own over the C API in include/kdrt.h.

_JOB = None


def _job_api(kdrt):
    global _JOB
    if _JOB is not None:
        return _JOB
    import ctypes as C

    lib = C.CDLL(kdrt.library_path())
    if not hasattr(lib, "kdrt_job_start"):
        _JOB = False
        return _JOB
    ro, rs = kdrt._lib.kdrt_render_options, kdrt._lib.kdrt_render_stats

    class JobOptions(C.Structure):
        _fields_ = [("render", ro), ("grid_spacing", C.c_uint32), ("interpolation", C.c_int32),
                    ("pieces_per_thread", C.c_uint32), ("reserved", C.c_uint32)]

    class JobProgress(C.Structure):
        _fields_ = [("frame", C.c_uint32), ("level", C.c_uint32), ("spacing", C.c_uint32),
                    ("final", C.c_int32), ("width", C.c_uint32), ("height", C.c_uint32),
                    ("pixels_traced", C.c_uint64), ("rays", C.c_uint64),
                    ("seconds", C.c_double), ("balance", C.c_double), ("rgb", C.c_void_p)]

    class JobLevel(C.Structure):
        _fields_ = [("spacing", C.c_uint32), ("reserved", C.c_uint32), ("pixels", C.c_uint64),
                    ("seconds", C.c_double), ("busy_max", C.c_double),
                    ("busy_mean", C.c_double), ("predicted", C.c_double)]

    class JobStats(C.Structure):
        _fields_ = [("frame", C.c_uint32), ("level_count", C.c_uint32), ("threads", C.c_int32),
                    ("status", C.c_int32), ("pixels_traced", C.c_uint64), ("render", rs),
                    ("levels", JobLevel * 16)]

    callback_t = C.CFUNCTYPE(C.c_int, C.c_void_p, C.POINTER(JobProgress))
    lib.kdrt_job_options_init.argtypes = [C.POINTER(JobOptions)]
    lib.kdrt_job_options_init.restype = None
    lib.kdrt_job_start.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(JobOptions), callback_t,
                                   C.c_void_p, C.POINTER(C.c_void_p)]
    lib.kdrt_job_start.restype = C.c_int
    lib.kdrt_job_restart.argtypes = [C.c_void_p, C.c_void_p, C.POINTER(JobOptions)]
    lib.kdrt_job_restart.restype = C.c_int
    lib.kdrt_job_wait.argtypes = [C.c_void_p]
    lib.kdrt_job_wait.restype = C.c_int
    lib.kdrt_job_get_stats.argtypes = [C.c_void_p, C.POINTER(JobStats)]
    lib.kdrt_job_get_stats.restype = C.c_int
    lib.kdrt_job_destroy.argtypes = [C.c_void_p]
    lib.kdrt_job_destroy.restype = None
    _JOB = dict(lib=lib, C=C, JobOptions=JobOptions, JobProgress=JobProgress, JobStats=JobStats,
                callback_t=callback_t)
    return _JOB


def jobs_available(kdrt):
    return bool(_job_api(kdrt))


class ProgressiveJob:
    """One kdrt_job kept for several frames (kdrt_job_restart), so thread start-up is paid once.
    frame() renders one frame and returns per-level records: spacing, pixels traced, rays,
    seconds since the frame started, balance, and (keep_images) a copy of the level's image."""

    def __init__(self, kdrt, tree, camera, threads=0, grid_spacing=32, interpolation=0,
                 keep_images=False, **render_fields):
        import numpy as np

        api = _job_api(kdrt)
        if not api:
            raise RuntimeError("this libkdrt has no kdrt_job API")
        C = api["C"]
        self._api, self._np, self._keep = api, np, keep_images
        self._tree, self._camera = tree, camera  # keep the Python owners alive
        o = api["JobOptions"]()
        api["lib"].kdrt_job_options_init(C.byref(o))
        ro = kdrt.RenderOptions(threads=threads, **render_fields)
        o.render = ro
        o.grid_spacing = grid_spacing
        o.interpolation = interpolation
        self._options = o
        self._levels = []

        def on_level(user, p):
            q = p.contents
            rec = {"level": q.level, "spacing": q.spacing, "final": bool(q.final),
                   "pixels_traced": q.pixels_traced, "rays": q.rays, "seconds": q.seconds,
                   "balance": q.balance}
            if self._keep:
                n = q.width * q.height * 3
                buf = (C.c_float * n).from_address(q.rgb)
                rec["image"] = np.frombuffer(buf, np.float32).reshape(q.height, q.width, 3).copy()
            self._levels.append(rec)
            return 0

        self._cb = api["callback_t"](on_level)
        self._job = None

    def frame(self):
        api, C = self._api, self._api["C"]
        self._levels = []
        if self._job is None:
            h = C.c_void_p()
            st = api["lib"].kdrt_job_start(self._tree._h, self._camera._h, C.byref(self._options),
                                           self._cb, None, C.byref(h))
            if st != 0:
                raise RuntimeError("kdrt_job_start failed: %d" % st)
            self._job = h
        else:
            st = api["lib"].kdrt_job_restart(self._job, self._camera._h, C.byref(self._options))
            if st != 0:
                raise RuntimeError("kdrt_job_restart failed: %d" % st)
        st = api["lib"].kdrt_job_wait(self._job)
        if st != 0:
            raise RuntimeError("kdrt_job_wait: %d" % st)
        stats = api["JobStats"]()
        api["lib"].kdrt_job_get_stats(self._job, C.byref(stats))
        levels = [dict(r) for r in self._levels]
        for i, r in enumerate(levels):
            if i < stats.level_count:
                lv = stats.levels[i]
                r["level_pixels"] = lv.pixels
                r["level_seconds"] = lv.seconds
                r["busy_max"], r["busy_mean"] = lv.busy_max, lv.busy_mean
        return {"threads": stats.threads, "seconds": stats.render.seconds, "levels": levels,
                "rays": (stats.render.primary_rays + stats.render.supersample_rays
                         + stats.render.shadow_rays + stats.render.reflection_rays
                         + stats.render.refraction_rays)}

    def close(self):
        if self._job is not None:
            self._api["lib"].kdrt_job_destroy(self._job)
            self._job = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
