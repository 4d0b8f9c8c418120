"""ctypes declarations of libkdrt: the public structs, the handle types and ONE table giving
argtypes/restype for every function that include/kdrt.h declares with KDRT_API.

Nothing here raises on a failed status; kdrt/__init__.py turns statuses into exceptions.
The structs mirror include/kdrt.h field by field (tests/python/test_abi.py pins their sizes).
"""
import ctypes
import ctypes.util
import os
from ctypes import (POINTER, Structure, c_char_p, c_double, c_float, c_int, c_int32, c_size_t,
                    c_uint32, c_uint64, c_void_p)

# The header version these declarations were written against. The library's major version must
# match (checked in load()); a newer minor only adds functions.
BINDING_VERSION = (0, 1, 0)

INVALID_ID = 0xFFFFFFFF

# ------------------------------------------------------------------------------------------
# Status codes (KDRT_STATUS_MAP; published values never change)
# ------------------------------------------------------------------------------------------
OK = 0
ERR_INVALID_ARGUMENT = -1
ERR_OUT_OF_MEMORY = -2
ERR_IO = -3
ERR_PARSE = -4
ERR_FORMAT = -5
ERR_VERSION = -6
ERR_CHECKSUM = -7
ERR_CANCELLED = -8
ERR_UNSUPPORTED = -9
ERR_INVALID_STATE = -10
ERR_LIMIT = -11
ERR_INTERNAL = -12

LOAD_IGNORE_NORMALS = 0x1
LOAD_IGNORE_TEXCOORDS = 0x2
LOAD_IGNORE_MTL = 0x4

LIGHT_POINT = 0
LIGHT_SPOT = 1
LIGHT_AREA = 2
LIGHT_TRIANGLES = 3

DIRECTION_UP = 0
DIRECTION_DOWN = 1
DIRECTION_LEFT = 2
DIRECTION_RIGHT = 3

AA_OFF = 0
AA_ADAPTIVE = 1
AA_JITTER = 2
AA_UNIFORM = 3

SCHEDULE_STATIC = 0
SCHEDULE_DYNAMIC = 1
SCHEDULE_GUIDED = 2

FILE_INFO_JSON = 0x1

IMAGE_AUTO = 0
IMAGE_PNG = 1
IMAGE_PPM = 2
IMAGE_PFM = 3
IMAGE_HDR = 4

INTERP_BILINEAR = 0
INTERP_THESIS = 1

JOB_MAX_LEVELS = 16

kdrt_status = c_int  # a C enum with negative values: int on every ABI we build for


class _Struct(Structure):
    """Structure with a readable repr and a plain-Python view of its fields."""

    def to_dict(self):
        out = {}
        for name, ctype in self._fields_:
            value = getattr(self, name)
            if isinstance(value, ctypes.Array):
                value = tuple(value)
            elif isinstance(value, bytes) or callable(value) or name.endswith("_user"):
                continue
            out[name] = value
        return out

    def __repr__(self):
        fields = ", ".join("%s=%r" % kv for kv in self.to_dict().items())
        return "%s(%s)" % (type(self).__name__, fields)


# ------------------------------------------------------------------------------------------
# Opaque handles: typed pointers to empty structures, so a scene can't be passed as a tree.
# ------------------------------------------------------------------------------------------
class kdrt_scene(Structure):
    pass


class kdrt_tree(Structure):
    pass


class kdrt_camera(Structure):
    pass


class kdrt_job(Structure):
    pass


scene_p = POINTER(kdrt_scene)
tree_p = POINTER(kdrt_tree)
camera_p = POINTER(kdrt_camera)
job_p = POINTER(kdrt_job)

# ------------------------------------------------------------------------------------------
# Callbacks
# ------------------------------------------------------------------------------------------
warning_fn = ctypes.CFUNCTYPE(None, c_void_p, c_char_p)
progress_fn = ctypes.CFUNCTYPE(c_int, c_void_p, c_double)


# ------------------------------------------------------------------------------------------
# Public structs, in header order
# ------------------------------------------------------------------------------------------
class kdrt_material(_Struct):
    _fields_ = [
        ("ambient", c_float * 3),
        ("diffuse", c_float * 3),
        ("specular", c_float * 3),
        ("emission", c_float * 3),
        ("transmission_filter", c_float * 3),
        ("shininess", c_float),
        ("reflectivity", c_float),
        ("transparency", c_float),
        ("ior", c_float),
        ("illum", c_int32),
    ]


class kdrt_light(_Struct):
    _fields_ = [
        ("type", c_int32),
        ("material", c_uint32),
        ("position", c_float * 3),
        ("direction", c_float * 3),
        ("edge_u", c_float * 3),
        ("edge_v", c_float * 3),
        ("color", c_float * 3),
        ("intensity", c_float),
        ("attenuation", c_float * 3),
        ("cone_angle", c_float),
        ("spot_exponent", c_float),
    ]


class kdrt_load_options(_Struct):
    _fields_ = [
        ("warning", warning_fn),
        ("warning_user", c_void_p),
        ("flags", c_uint32),
        ("reserved", c_uint32),
    ]


class kdrt_scene_info(_Struct):
    _fields_ = [
        ("triangle_count", c_uint64),
        ("vertex_count", c_uint64),
        ("normal_count", c_uint64),
        ("texcoord_count", c_uint64),
        ("material_count", c_uint32),
        ("light_count", c_uint32),
        ("warning_count", c_uint32),
        ("group_count", c_uint32),
        ("bounds_min", c_float * 3),
        ("bounds_max", c_float * 3),
        ("memory_bytes", c_uint64),
    ]


class kdrt_build_options(_Struct):
    _fields_ = [
        ("cost_traversal", c_float),
        ("cost_intersect", c_float),
        ("empty_bonus", c_float),
        ("max_depth", c_uint32),
        ("min_leaf_size", c_uint32),
        ("threads", c_int32),
        ("progress", progress_fn),
        ("progress_user", c_void_p),
    ]


class kdrt_tree_stats(_Struct):
    _fields_ = [
        ("node_count", c_uint64),
        ("leaf_count", c_uint64),
        ("empty_leaf_count", c_uint64),
        ("triangle_refs", c_uint64),
        ("bytes", c_uint64),
        ("max_depth", c_uint32),
        ("reserved", c_uint32),
        ("average_leaf_depth", c_double),
        ("average_leaf_triangles", c_double),
        ("sah_cost", c_double),
        ("build_seconds", c_double),
    ]


class kdrt_ray(_Struct):
    _fields_ = [
        ("org", c_float * 3),
        ("tnear", c_float),
        ("dir", c_float * 3),
        ("tfar", c_float),
    ]


class kdrt_hit(_Struct):
    _fields_ = [
        ("t", c_float),
        ("u", c_float),
        ("v", c_float),
        ("prim", c_uint32),
    ]


class kdrt_ray_batch(_Struct):
    _fields_ = [
        ("count", c_size_t),
        ("org", POINTER(c_float)),
        ("dir", POINTER(c_float)),
        ("tnear", POINTER(c_float)),
        ("tfar", POINTER(c_float)),
        ("tnear_all", c_float),
        ("tfar_all", c_float),
    ]


class kdrt_render_options(_Struct):
    _fields_ = [
        ("max_depth", c_uint32),
        ("min_contribution", c_float),
        ("background", c_float * 3),
        ("ambient", c_float * 3),
        ("area_light_samples", c_uint32),
        ("shadows", c_int32),
        ("aa_mode", c_int32),
        ("aa_threshold", c_float),
        ("aa_max_depth", c_uint32),
        ("aa_grid", c_uint32),
        ("threads", c_int32),
        ("schedule", c_int32),
        ("chunk", c_uint32),
        ("tile_size", c_uint32),
        ("reserved", c_uint32),
        ("seed", c_uint64),
        ("progress", progress_fn),
        ("progress_user", c_void_p),
    ]


class kdrt_render_stats(_Struct):
    _fields_ = [
        ("primary_rays", c_uint64),
        ("supersample_rays", c_uint64),
        ("shadow_rays", c_uint64),
        ("reflection_rays", c_uint64),
        ("refraction_rays", c_uint64),
        ("pixels_supersampled", c_uint64),
        ("seconds", c_double),
        ("mrays_per_second", c_double),
    ]


class kdrt_job_options(_Struct):
    _fields_ = [
        ("render", kdrt_render_options),
        ("grid_spacing", c_uint32),
        ("interpolation", c_int32),
        ("pieces_per_thread", c_uint32),
        ("reserved", c_uint32),
    ]


class kdrt_job_progress(_Struct):
    _fields_ = [
        ("frame", c_uint32),
        ("level", c_uint32),
        ("spacing", c_uint32),
        ("final", c_int32),
        ("width", c_uint32),
        ("height", c_uint32),
        ("pixels_traced", c_uint64),
        ("rays", c_uint64),
        ("seconds", c_double),
        ("balance", c_double),
        ("rgb", POINTER(c_float)),  # borrowed, valid only during the callback
    ]


# The callback receives a pointer to the progress record (valid during the call only).
job_fn = ctypes.CFUNCTYPE(c_int, c_void_p, POINTER(kdrt_job_progress))


class kdrt_job_level(_Struct):
    _fields_ = [
        ("spacing", c_uint32),
        ("reserved", c_uint32),
        ("pixels", c_uint64),
        ("seconds", c_double),
        ("busy_max", c_double),
        ("busy_mean", c_double),
        ("predicted", c_double),
    ]


class kdrt_job_stats(_Struct):
    _fields_ = [
        ("frame", c_uint32),
        ("level_count", c_uint32),
        ("threads", c_int32),
        ("status", c_int32),
        ("pixels_traced", c_uint64),
        ("render", kdrt_render_stats),
        ("levels", kdrt_job_level * JOB_MAX_LEVELS),
    ]


# Sizes in bytes on LP64, as the C ABI lays the structs out; tests/python/test_abi.py asserts
# ctypes agrees (and tests/unit/test_status.c pins the ones the C side checks).
STRUCT_SIZES = {
    "kdrt_material": 20 * 4,
    "kdrt_light": 23 * 4,
    "kdrt_load_options": 24,
    "kdrt_scene_info": 80,
    "kdrt_build_options": 40,
    "kdrt_tree_stats": 80,
    "kdrt_ray": 32,
    "kdrt_hit": 16,
    "kdrt_ray_batch": 48,
    "kdrt_render_options": 104,
    "kdrt_render_stats": 64,
    "kdrt_job_options": 104 + 16,
    "kdrt_job_progress": 64,
    "kdrt_job_level": 48,
    "kdrt_job_stats": 24 + 64 + 16 * 48,
}

f32p = POINTER(c_float)
u32p = POINTER(c_uint32)
i32p = POINTER(c_int32)

# ------------------------------------------------------------------------------------------
# THE table: (name, argtypes, restype) for every KDRT_API function, in header order.
# tests/python/test_abi.py parses include/kdrt.h and fails when a declaration is missing here.
# ------------------------------------------------------------------------------------------
FUNCTIONS = [
    # version and status
    ("kdrt_version_string", [], c_char_p),
    ("kdrt_version_number", [], c_uint32),
    ("kdrt_status_name", [kdrt_status], c_char_p),
    ("kdrt_status_string", [kdrt_status], c_char_p),
    ("kdrt_last_error", [], c_char_p),
    # materials and lights
    ("kdrt_material_init", [POINTER(kdrt_material)], None),
    ("kdrt_light_init", [POINTER(kdrt_light)], None),
    # scene
    ("kdrt_load_options_init", [POINTER(kdrt_load_options)], None),
    ("kdrt_scene_load", [c_char_p, POINTER(kdrt_load_options), POINTER(scene_p)], kdrt_status),
    ("kdrt_scene_create", [POINTER(scene_p)], kdrt_status),
    ("kdrt_scene_retain", [scene_p], None),
    ("kdrt_scene_release", [scene_p], None),
    ("kdrt_scene_add_mesh", [scene_p, f32p, c_uint32, u32p, c_uint32, f32p, f32p, c_uint32, u32p],
     kdrt_status),
    ("kdrt_scene_add_material", [scene_p, POINTER(kdrt_material), c_char_p, u32p], kdrt_status),
    ("kdrt_scene_add_light", [scene_p, POINTER(kdrt_light), u32p], kdrt_status),
    ("kdrt_scene_remove_light", [scene_p, c_uint32], kdrt_status),
    ("kdrt_scene_get_info", [scene_p, POINTER(kdrt_scene_info)], kdrt_status),
    ("kdrt_scene_get_material", [scene_p, c_uint32, POINTER(kdrt_material)], kdrt_status),
    ("kdrt_scene_material_name", [scene_p, c_uint32], c_char_p),
    ("kdrt_scene_set_material", [scene_p, c_uint32, POINTER(kdrt_material)], kdrt_status),
    ("kdrt_scene_set_default_material", [scene_p, POINTER(kdrt_material)], kdrt_status),
    ("kdrt_scene_get_default_material", [scene_p, POINTER(kdrt_material)], kdrt_status),
    ("kdrt_scene_get_light", [scene_p, c_uint32, POINTER(kdrt_light)], kdrt_status),
    ("kdrt_scene_get_triangle", [scene_p, c_uint64, f32p, u32p], kdrt_status),
    ("kdrt_scene_get_arrays", [scene_p, POINTER(f32p), POINTER(u32p)], kdrt_status),
    # kD-tree
    ("kdrt_build_options_init", [POINTER(kdrt_build_options)], None),
    ("kdrt_tree_build", [scene_p, POINTER(kdrt_build_options), POINTER(tree_p)], kdrt_status),
    ("kdrt_tree_retain", [tree_p], None),
    ("kdrt_tree_release", [tree_p], None),
    ("kdrt_tree_scene", [tree_p], scene_p),
    ("kdrt_tree_get_stats", [tree_p, POINTER(kdrt_tree_stats)], kdrt_status),
    ("kdrt_tree_intersect", [tree_p, POINTER(kdrt_ray), POINTER(kdrt_hit)], kdrt_status),
    ("kdrt_tree_occluded", [tree_p, POINTER(kdrt_ray), i32p], kdrt_status),
    # The batch functions take raw addresses (c_void_p) for the output arrays: numpy hands us
    # ints from ndarray.ctypes.data, which avoids building a ctypes pointer object per array
    # per call (part of keeping the per-call overhead small, see tests/bench/bench_python.py).
    ("kdrt_tree_intersect_batch",
     [tree_p, POINTER(kdrt_ray_batch), c_void_p, c_void_p, c_void_p, c_void_p, c_int32],
     kdrt_status),
    ("kdrt_tree_occluded_batch", [tree_p, POINTER(kdrt_ray_batch), c_void_p, c_int32],
     kdrt_status),
    # .kdtree files
    ("kdrt_tree_save", [tree_p, c_char_p], kdrt_status),
    ("kdrt_tree_load", [c_char_p, POINTER(tree_p)], kdrt_status),
    ("kdrt_tree_verify_file", [c_char_p], kdrt_status),
    ("kdrt_tree_file_info", [c_char_p, c_uint32, c_void_p, c_size_t, POINTER(c_size_t)],
     kdrt_status),
    ("kdrt_scene_hash", [scene_p, POINTER(c_uint64)], kdrt_status),
    ("kdrt_tree_scene_hash", [tree_p, POINTER(c_uint64)], kdrt_status),
    # camera
    ("kdrt_camera_create", [f32p, f32p, f32p, c_float, c_uint32, c_uint32, POINTER(camera_p)],
     kdrt_status),
    ("kdrt_camera_retain", [camera_p], None),
    ("kdrt_camera_release", [camera_p], None),
    ("kdrt_camera_set_view", [camera_p, f32p, f32p, f32p], kdrt_status),
    ("kdrt_camera_set_fov", [camera_p, c_float], kdrt_status),
    ("kdrt_camera_set_size", [camera_p, c_uint32, c_uint32], kdrt_status),
    ("kdrt_camera_get_view", [camera_p, f32p, f32p, f32p], kdrt_status),
    ("kdrt_camera_get_lens", [camera_p, f32p, u32p, u32p], kdrt_status),
    ("kdrt_camera_tilt", [camera_p, c_int, c_float], kdrt_status),
    ("kdrt_camera_zoom", [camera_p, c_float], kdrt_status),
    ("kdrt_camera_orbit", [camera_p, f32p, c_int, c_float], kdrt_status),
    ("kdrt_camera_fit", [camera_p, f32p, f32p], kdrt_status),
    ("kdrt_camera_fit_scene", [camera_p, scene_p], kdrt_status),
    ("kdrt_camera_ray", [camera_p, c_float, c_float, POINTER(kdrt_ray)], kdrt_status),
    # rendering
    ("kdrt_render_options_init", [POINTER(kdrt_render_options)], None),
    ("kdrt_render", [tree_p, camera_p, POINTER(kdrt_render_options), c_void_p,
                     POINTER(kdrt_render_stats)], kdrt_status),
    ("kdrt_render_tile", [tree_p, camera_p, POINTER(kdrt_render_options), c_uint32, c_uint32,
                          c_uint32, c_uint32, c_void_p, POINTER(kdrt_render_stats)], kdrt_status),
    ("kdrt_image_write", [c_char_p, c_void_p, c_uint32, c_uint32, c_int], kdrt_status),
    # progressive render jobs (the callback argument may be None: no callback)
    ("kdrt_job_options_init", [POINTER(kdrt_job_options)], None),
    ("kdrt_job_start", [tree_p, camera_p, POINTER(kdrt_job_options), job_fn, c_void_p,
                        POINTER(job_p)], kdrt_status),
    ("kdrt_job_restart", [job_p, camera_p, POINTER(kdrt_job_options)], kdrt_status),
    ("kdrt_job_cancel", [job_p], None),
    ("kdrt_job_wait", [job_p], kdrt_status),
    ("kdrt_job_copy_image", [job_p, c_void_p, u32p, u32p], kdrt_status),
    ("kdrt_job_get_stats", [job_p, POINTER(kdrt_job_stats)], kdrt_status),
    ("kdrt_job_destroy", [job_p], None),
]


class _Missing:
    """Stands in for a table function the loaded library does not export (an older build)."""

    def __init__(self, name):
        self.__name__ = name

    def __call__(self, *args):
        raise _missing_error(self.__name__)


def _missing_error(name):
    # Imported lazily to avoid a cycle; kdrt/__init__ defines the exception classes.
    from . import UnsupportedError
    return UnsupportedError(ERR_UNSUPPORTED, "%s is not exported by %s" % (name, C.path))


class _Namespace:
    """The bound functions as attributes (C.kdrt_scene_create(...)). Wrappers look them up at
    call time, so a test can swap one for a counting proxy."""

    path = None
    handle = None
    missing = ()


C = _Namespace()


def _candidates():
    env = os.environ.get("KDRT_LIBRARY")
    if env:
        if os.path.isdir(env):
            yield os.path.join(env, "libkdrt.so")
        else:
            yield env
        return  # an explicit choice is not second-guessed
    here = os.path.dirname(os.path.abspath(__file__))
    for name in ("libkdrt.so", "libkdrt.so.%d" % BINDING_VERSION[0]):
        for d in (here, os.path.join(here, "lib")):
            p = os.path.join(d, name)
            if os.path.exists(p):
                yield p
    found = ctypes.util.find_library("kdrt")
    if found:
        yield found
    yield "libkdrt.so.%d" % BINDING_VERSION[0]  # the dynamic loader's own search (LD_LIBRARY_PATH)


def load():
    """Find, open and bind libkdrt. Order: $KDRT_LIBRARY (a file, or a directory holding
    libkdrt.so), a libkdrt.so next to this package, then the system (ctypes.util.find_library,
    then the loader's search path). Raises ImportError when none loads or the major version
    differs from the binding's."""
    errors = []
    lib = None
    for path in _candidates():
        try:
            lib = ctypes.CDLL(path)
            C.path = path
            break
        except OSError as e:
            errors.append("%s: %s" % (path, e))
    if lib is None:
        raise ImportError("kdrt: cannot load libkdrt (set KDRT_LIBRARY to the path of "
                          "libkdrt.so):\n  " + "\n  ".join(errors))
    missing = []
    for name, argtypes, restype in FUNCTIONS:
        try:
            fn = getattr(lib, name)
        except AttributeError:
            missing.append(name)
            setattr(C, name, _Missing(name))
            continue
        fn.argtypes = argtypes
        fn.restype = restype
        setattr(C, name, fn)
    C.handle = lib
    C.missing = tuple(missing)
    if "kdrt_version_number" in missing:
        raise ImportError("kdrt: %s does not look like libkdrt (no kdrt_version_number)" % C.path)
    number = C.kdrt_version_number()
    major = number // 10000
    if major != BINDING_VERSION[0]:
        raise ImportError("kdrt: %s is libkdrt %d.%d.%d; these bindings need major version %d"
                          % (C.path, major, number // 100 % 100, number % 100, BINDING_VERSION[0]))
    return C


def header_functions(header_text):
    """Names of the functions declared with KDRT_API in the text of kdrt.h (the rule of
    tests/unit/check_exports.sh: the identifier directly before the first '(' of a declaration
    that mentions KDRT_API), ignoring comments and preprocessor lines."""
    import re
    text = re.sub(r"/\*.*?\*/", " ", header_text, flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    text = re.sub(r"^[ \t]*#(?:[^\n]*\\\n)*[^\n]*", " ", text, flags=re.M)
    names = []
    for decl in text.split(";"):
        if "KDRT_API" not in decl or "(" not in decl:
            continue
        head = decl.split("(")[0].split()
        name = head[-1].lstrip("*") if head else ""
        if name.startswith("kdrt_"):
            names.append(name)
    return names
