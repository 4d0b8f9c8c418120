"""libkdrt for Python: SAH kD-tree ray tracing of triangle scenes, with numpy arrays in and out.

    import numpy as np, kdrt
    with kdrt.Scene.load("bunny.obj") as scene, kdrt.Tree.build(scene) as tree:
        hits = tree.intersect(origins, directions)      # (N, 3) float32 arrays, no copies
        hits.t, hits.prim, hits.u, hits.v               # inf / -1 where a ray misses

Pure ctypes over libkdrt.so (see kdrt/_lib.py for the declarations and the library lookup:
$KDRT_LIBRARY, then next to this package, then the system).

Arrays. Ray queries (Tree.intersect, Tree.occluded) never copy their inputs: origins and
directions must be C-contiguous float32 arrays of shape (N, 3), and per-ray tnear/tfar
C-contiguous float32 arrays of shape (N,); a wrong dtype raises TypeError (convert with
a.astype(np.float32)), a wrong shape or layout ValueError (np.ascontiguousarray). Inputs that the
C library copies anyway (meshes, images to write) are converted as needed.

Errors. Every failed call raises a KdrtError subclass whose message is the library's detail
(kdrt_last_error()), e.g. ParseError("bad.obj:3: face index 9 out of range (3 vertices)").

Lifetimes. Scene, Tree and Camera own one reference to their C object and drop it in close()
(or at the end of a `with` block, or when garbage-collected). A Tree keeps its scene alive; the
arrays Scene.positions and Scene.indices keep the scene alive while they exist.
"""
import atexit
import collections
import ctypes
import math
import os
import threading
import weakref

import numpy as np

from . import _lib
from ._lib import INVALID_ID

__all__ = [
    "KdrtError", "InvalidArgumentError", "OutOfMemoryError", "KdrtIOError", "ParseError",
    "FormatError", "VersionError", "ChecksumError", "CancelledError", "UnsupportedError",
    "InvalidStateError", "LimitError", "InternalError",
    "Material", "Light", "Scene", "Tree", "Camera", "Hits", "Hit", "SceneInfo", "TreeStats",
    "RenderOptions", "RenderStats", "render", "render_tile", "Job", "JobOptions", "JobStats",
    "JobLevel", "Progress", "write_image", "read_pfm",
    "verify_file", "file_info", "version", "version_string", "library_path", "INVALID_ID",
]

_C = _lib.load()


# ------------------------------------------------------------------------------------------
# Errors
# ------------------------------------------------------------------------------------------
class KdrtError(Exception):
    """A libkdrt call failed. .status is the kdrt_status code, .status_name its enumerator
    ("KDRT_ERR_PARSE"), .message the library's detail message."""

    def __init__(self, status, message=""):
        self.status = int(status)
        self.status_name = _C.kdrt_status_name(self.status).decode()
        if not message:
            message = _C.kdrt_status_string(self.status).decode()
        self.message = message
        super().__init__(message)

    def __str__(self):
        return self.message

    def __reduce__(self):
        return (type(self), (self.status, self.message))


class InvalidArgumentError(KdrtError, ValueError):
    """KDRT_ERR_INVALID_ARGUMENT"""


class OutOfMemoryError(KdrtError, MemoryError):
    """KDRT_ERR_OUT_OF_MEMORY"""


class KdrtIOError(KdrtError, OSError):
    """KDRT_ERR_IO: a file could not be opened, read or written."""


class ParseError(KdrtError):
    """KDRT_ERR_PARSE: malformed OBJ/MTL; the message says "file:line: what"."""


class FormatError(KdrtError):
    """KDRT_ERR_FORMAT: malformed or inconsistent .kdtree file."""


class VersionError(KdrtError):
    """KDRT_ERR_VERSION: unsupported file format version."""


class ChecksumError(KdrtError):
    """KDRT_ERR_CHECKSUM"""


class CancelledError(KdrtError):
    """KDRT_ERR_CANCELLED: a progress callback asked to stop."""


class UnsupportedError(KdrtError, NotImplementedError):
    """KDRT_ERR_UNSUPPORTED (also raised for a function this build of the library lacks)."""


class InvalidStateError(KdrtError):
    """KDRT_ERR_INVALID_STATE (also raised when using a closed object)."""


class LimitError(KdrtError):
    """KDRT_ERR_LIMIT: input exceeds a size limit."""


class InternalError(KdrtError):
    """KDRT_ERR_INTERNAL"""


_ERRORS = {
    _lib.ERR_INVALID_ARGUMENT: InvalidArgumentError,
    _lib.ERR_OUT_OF_MEMORY: OutOfMemoryError,
    _lib.ERR_IO: KdrtIOError,
    _lib.ERR_PARSE: ParseError,
    _lib.ERR_FORMAT: FormatError,
    _lib.ERR_VERSION: VersionError,
    _lib.ERR_CHECKSUM: ChecksumError,
    _lib.ERR_CANCELLED: CancelledError,
    _lib.ERR_UNSUPPORTED: UnsupportedError,
    _lib.ERR_INVALID_STATE: InvalidStateError,
    _lib.ERR_LIMIT: LimitError,
    _lib.ERR_INTERNAL: InternalError,
}


def _error(status):
    """The exception for a failed status, carrying this thread's kdrt_last_error()."""
    msg = _C.kdrt_last_error()
    msg = msg.decode("utf-8", "replace") if msg else ""
    return _ERRORS.get(status, KdrtError)(status, msg)


def _check(status):
    if status != 0:
        raise _error(status)


def _closed(what):
    return InvalidStateError(_lib.ERR_INVALID_STATE, "%s is closed" % what)


class _CallbackGuard:
    """Runs a Python callback that C calls (Tree.build's progress, a Job's callback). An exception
    cannot unwind through the C frames, so the first one is kept, the C side is told to stop (the
    callback returns 1, "cancel"), and the Python caller re-raises it once C has returned. After
    a failure, later calls return 1 without running the callback again."""

    def __init__(self):
        self.failures = []

    @property
    def failed(self):
        return bool(self.failures)

    def call(self, fn, *args):
        if self.failures:
            return 1
        try:
            return 1 if fn(*args) else 0
        except BaseException as e:  # re-raised by reraise() in the thread that waits for C
            self.failures.append(e)
            return 1

    def reraise(self):
        """Raise the kept exception (once; the guard is then clear for the next C call)."""
        if self.failures:
            e = self.failures[0]
            del self.failures[:]
            raise e


_lib._missing_error = lambda name: UnsupportedError(
    _lib.ERR_UNSUPPORTED, "%s is not exported by %s" % (name, _C.path))


# ------------------------------------------------------------------------------------------
# Version
# ------------------------------------------------------------------------------------------
def version_string():
    """The library's version, "MAJOR.MINOR.PATCH"."""
    return _C.kdrt_version_string().decode()


def version():
    """The library's version as a (major, minor, patch) tuple."""
    n = _C.kdrt_version_number()
    return (n // 10000, n // 100 % 100, n % 100)


def library_path():
    """The path (or loader name) of the libkdrt that was loaded."""
    return _C.path


def status_name(status):
    """The enumerator name of a status code, e.g. status_name(-4) == "KDRT_ERR_PARSE"."""
    return _C.kdrt_status_name(int(status)).decode()


def status_string(status):
    """A short English description of a status code."""
    return _C.kdrt_status_string(int(status)).decode()


def last_error():
    """The detail message of the last failure on this thread ("" when none)."""
    return _C.kdrt_last_error().decode("utf-8", "replace")


# ------------------------------------------------------------------------------------------
# Plain structs
# ------------------------------------------------------------------------------------------
def _set_fields(struct, fields, what):
    names = {n for n, _ in struct._fields_}
    for key, value in fields.items():
        if key not in names or key == "reserved":
            raise TypeError("%s has no field %r" % (what, key))
        setattr(struct, key, value)


class Material(_lib.kdrt_material):
    """kdrt_material: Material(diffuse=(1, 0, 0), shininess=50, ...) starts from the library's
    defaults (kdrt_material_init). .name is set on materials read from a scene."""

    name = None

    def __init__(self, name=None, **fields):
        super().__init__()
        _C.kdrt_material_init(ctypes.byref(self))
        _set_fields(self, fields, "Material")
        if name is not None:
            self.name = name

    def __repr__(self):
        return "Material(name=%r, %s)" % (self.name, super().__repr__()[9:-1])


_LIGHT_TYPES = {"point": _lib.LIGHT_POINT, "spot": _lib.LIGHT_SPOT, "area": _lib.LIGHT_AREA,
                "triangles": _lib.LIGHT_TRIANGLES}


class Light(_lib.kdrt_light):
    """kdrt_light: Light("point", position=(0, 2, 0), intensity=5) starts from the library's
    defaults (kdrt_light_init). type is "point", "spot", "area", "triangles" or the integer."""

    def __init__(self, type="point", **fields):
        super().__init__()
        _C.kdrt_light_init(ctypes.byref(self))
        self.type = _LIGHT_TYPES[type] if isinstance(type, str) else int(type)
        _set_fields(self, fields, "Light")

    @property
    def type_name(self):
        for k, v in _LIGHT_TYPES.items():
            if v == self.type:
                return k
        return str(self.type)


SceneInfo = _lib.kdrt_scene_info
TreeStats = _lib.kdrt_tree_stats
RenderStats = _lib.kdrt_render_stats


def _as_struct(cls, value, what):
    if isinstance(value, cls):
        return value
    if isinstance(value, _lib.kdrt_material if cls is Material else _lib.kdrt_light):
        out = cls()
        ctypes.memmove(ctypes.byref(out), ctypes.byref(value), ctypes.sizeof(out))
        return out
    if isinstance(value, dict):
        return cls(**value)
    raise TypeError("%s must be a %s or a dict of its fields, not %s"
                    % (what, cls.__name__, type(value).__name__))


def _vec3(value, what):
    a = np.ascontiguousarray(value, dtype=np.float32)
    if a.shape != (3,):
        raise ValueError("%s must have 3 components, got shape %s" % (what, a.shape))
    return a


def _f32p(a):
    return a.ctypes.data_as(_lib.f32p)


def _mesh_array(value, what, columns, dtype):
    a = np.ascontiguousarray(value, dtype=dtype)
    if a.ndim == 1 and a.size % columns == 0:
        a = a.reshape(-1, columns)
    if a.ndim != 2 or a.shape[1] != columns:
        raise ValueError("%s must have shape (N, %d), got %s" % (what, columns, a.shape))
    return a


# ------------------------------------------------------------------------------------------
# Scene
# ------------------------------------------------------------------------------------------
class _Closable:
    """Shared lifetime protocol of the handle classes: `closed`, `with` and release on garbage
    collection. Subclasses set self._handle and define close()."""

    _handle = None

    @property
    def closed(self):
        return not self._handle

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


class _SceneRef:
    """One extra reference to a C scene, dropped when the last array borrowing from it dies."""

    def __init__(self, handle):
        _C.kdrt_scene_retain(handle)
        self.handle = handle

    def __del__(self):
        release = getattr(_C, "kdrt_scene_release", None)
        if release is not None and self.handle:
            release(self.handle)
            self.handle = None


def _borrowed_array(address, count, ctype, dtype, shape, keep):
    if count == 0 or not address:
        return np.empty(shape, dtype=dtype)
    buf = (ctype * count).from_address(address)
    buf._kdrt_keep = keep  # the array's base chain ends here, so the scene outlives the array
    a = np.frombuffer(buf, dtype=dtype).reshape(shape)
    a.flags.writeable = False
    return a


class Scene(_Closable):
    """A triangle scene with materials and lights (kdrt_scene). Create one with Scene.load(),
    Scene.create() or Scene.from_arrays()."""

    def __init__(self, _handle):
        if not isinstance(_handle, _lib.scene_p) or not _handle:
            raise TypeError("use Scene.load(), Scene.create() or Scene.from_arrays()")
        self._handle = _handle
        self._views = weakref.WeakSet()
        self.warnings = []

    # -- construction ------------------------------------------------------------------
    @classmethod
    def create(cls):
        """An empty scene."""
        h = _lib.scene_p()
        _check(_C.kdrt_scene_create(ctypes.byref(h)))
        return cls(h)

    @classmethod
    def load(cls, path, ignore_normals=False, ignore_texcoords=False, ignore_mtl=False,
             warnings=None):
        """Load a Wavefront OBJ (.obj or .obj.gz) with its MTL files. Warnings ("file:line:
        text") are collected in scene.warnings and, if warnings is a callable, passed to it as
        they occur. Raises KdrtIOError, ParseError, LimitError, ..."""
        opts = _lib.kdrt_load_options()
        _C.kdrt_load_options_init(ctypes.byref(opts))
        opts.flags = ((_lib.LOAD_IGNORE_NORMALS if ignore_normals else 0)
                      | (_lib.LOAD_IGNORE_TEXCOORDS if ignore_texcoords else 0)
                      | (_lib.LOAD_IGNORE_MTL if ignore_mtl else 0))
        collected = []
        failures = []

        def on_warning(user, message):
            text = message.decode("utf-8", "replace") if message else ""
            collected.append(text)
            if warnings is not None:
                try:
                    warnings(text)
                except BaseException as e:  # cannot unwind through C; re-raised below
                    failures.append(e)

        callback = _lib.warning_fn(on_warning)  # referenced until the call returns
        opts.warning = callback
        h = _lib.scene_p()
        status = _C.kdrt_scene_load(os.fsencode(path), ctypes.byref(opts), ctypes.byref(h))
        if status != 0:
            raise _error(status)
        scene = cls(h)
        scene.warnings = collected
        if failures:
            scene.close()
            raise failures[0]
        return scene

    @classmethod
    def from_arrays(cls, vertices, faces, normals=None, texcoords=None, materials=(),
                    lights=(), material=None):
        """A scene of one mesh: vertices (V, 3) floats, faces (F, 3) vertex indices, optional
        per-vertex normals (V, 3) and texcoords (V, 2). materials is a sequence of Material (or
        dicts of fields, or (name, Material) pairs); the mesh uses materials[material], or the
        default material when material is None. lights is a sequence of Light (or dicts)."""
        scene = cls.create()
        try:
            for m in materials:
                if isinstance(m, tuple) and len(m) == 2 and isinstance(m[0], str):
                    scene.add_material(m[1], name=m[0])
                else:
                    scene.add_material(m)
            scene.add_mesh(vertices, faces, normals, texcoords, material)
            for light in lights:
                scene.add_light(light)
        except BaseException:
            scene.close()
            raise
        return scene

    # -- lifetime ----------------------------------------------------------------------
    @property
    def _h(self):
        if not self._handle:
            raise _closed("scene")
        return self._handle

    def close(self):
        """Drop this object's reference (trees built from it and borrowed arrays keep the C
        scene alive). Safe to call twice."""
        h, self._handle = self._handle, None
        if h:
            _C.kdrt_scene_release(h)

    def share(self):
        """Another Scene object owning its own reference to the same C scene (kdrt_scene_retain):
        closing one leaves the other usable."""
        _C.kdrt_scene_retain(self._h)
        return Scene(self._handle)

    def __repr__(self):
        if self.closed:
            return "<kdrt.Scene closed>"
        i = self.info
        return "<kdrt.Scene %d triangles, %d materials, %d lights>" % (
            i.triangle_count, i.material_count, i.light_count)

    # -- contents ----------------------------------------------------------------------
    def add_mesh(self, vertices, faces, normals=None, texcoords=None, material=None):
        """Append a mesh (the arrays are copied); returns the scene-wide index of its first
        triangle. material: an index into the scene's materials, or None for the default."""
        if any(True for _ in self._views):
            raise InvalidStateError(_lib.ERR_INVALID_STATE,
                                    "Scene.add_mesh: arrays borrowed from scene.positions/indices "
                                    "are still alive; adding a mesh would invalidate them")
        v = _mesh_array(vertices, "vertices", 3, np.float32)
        f = np.asarray(faces)
        if f.size and f.dtype.kind not in "iu":
            raise TypeError("faces must be integer vertex indices, not %s" % f.dtype)
        f = _mesh_array(f, "faces", 3, np.int64)
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise InvalidArgumentError(
                _lib.ERR_INVALID_ARGUMENT, "Scene.add_mesh: face index %d out of range "
                "(%d vertices)" % (f.min() if f.min() < 0 else f.max(), len(v)))
        if len(v) >= INVALID_ID or len(f) >= INVALID_ID:
            raise LimitError(_lib.ERR_LIMIT, "Scene.add_mesh: more than 2^32-2 elements")
        f = f.astype(np.uint32)
        n = None if normals is None else _mesh_array(normals, "normals", 3, np.float32)
        t = None if texcoords is None else _mesh_array(texcoords, "texcoords", 2, np.float32)
        for name, a in (("normals", n), ("texcoords", t)):
            if a is not None and len(a) != len(v):
                raise ValueError("%s must have one row per vertex (%d), got %d"
                                 % (name, len(v), len(a)))
        first = ctypes.c_uint32()
        _check(_C.kdrt_scene_add_mesh(
            self._h, _f32p(v), len(v), f.ctypes.data_as(_lib.u32p), len(f),
            None if n is None else _f32p(n), None if t is None else _f32p(t),
            INVALID_ID if material is None else int(material), ctypes.byref(first)))
        return first.value

    def add_material(self, material=None, name=None, **fields):
        """Append a material (a Material, a dict of fields, or keyword fields over the
        defaults); returns its index."""
        m = Material(**fields) if material is None else _as_struct(Material, material, "material")
        if material is not None and fields:
            _set_fields(m, fields, "Material")
        if name is None:
            name = m.name
        index = ctypes.c_uint32()
        _check(_C.kdrt_scene_add_material(self._h, ctypes.byref(m),
                                          None if name is None else name.encode(),
                                          ctypes.byref(index)))
        return index.value

    def set_material(self, index, material):
        """Replace material `index` with a copy of material."""
        m = _as_struct(Material, material, "material")
        _check(_C.kdrt_scene_set_material(self._h, int(index), ctypes.byref(m)))

    @property
    def default_material(self):
        """A copy of the material of triangles that have none (every triangle of a scene
        without materials). Assign a Material or a dict of fields to replace it; it is not
        stored in .kdtree files."""
        m = Material()
        _check(_C.kdrt_scene_get_default_material(self._h, ctypes.byref(m)))
        return m

    @default_material.setter
    def default_material(self, material):
        m = _as_struct(Material, material, "material")
        _check(_C.kdrt_scene_set_default_material(self._h, ctypes.byref(m)))

    def material(self, index):
        """A copy of material `index`, with .name."""
        m = Material()
        _check(_C.kdrt_scene_get_material(self._h, int(index), ctypes.byref(m)))
        name = _C.kdrt_scene_material_name(self._h, int(index))
        m.name = name.decode("utf-8", "replace") if name is not None else None
        return m

    def material_name(self, index):
        """The name of material `index`, or None when out of range."""
        name = _C.kdrt_scene_material_name(self._h, int(index))
        return None if name is None else name.decode("utf-8", "replace")

    @property
    def materials(self):
        """Copies of all materials (each with .name)."""
        return [self.material(i) for i in range(self.info.material_count)]

    def add_light(self, light=None, **fields):
        """Append a light (a Light, a dict of fields, or keyword fields); returns its index."""
        if light is None:
            light = Light(**fields)
        else:
            light = _as_struct(Light, light, "light")
            _set_fields(light, fields, "Light")
        index = ctypes.c_uint32()
        _check(_C.kdrt_scene_add_light(self._h, ctypes.byref(light), ctypes.byref(index)))
        return index.value

    def remove_light(self, index):
        """Remove light `index`; later lights move down by one."""
        _check(_C.kdrt_scene_remove_light(self._h, int(index)))

    def light(self, index):
        """A copy of light `index`."""
        light = Light()
        _check(_C.kdrt_scene_get_light(self._h, int(index), ctypes.byref(light)))
        return light

    @property
    def lights(self):
        return [self.light(i) for i in range(self.info.light_count)]

    @property
    def hash(self):
        """kdrt_scene_hash(): a 64-bit hash of the geometry and materials (not the lights),
        equal to Tree.scene_hash of a tree built from (or saved with) this scene."""
        h = ctypes.c_uint64()
        _check(_C.kdrt_scene_hash(self._h, ctypes.byref(h)))
        return h.value

    @property
    def info(self):
        """kdrt_scene_info: triangle_count, vertex_count, ..., bounds_min, bounds_max."""
        info = SceneInfo()
        _check(_C.kdrt_scene_get_info(self._h, ctypes.byref(info)))
        return info

    def __len__(self):
        return self.info.triangle_count

    def triangle(self, index):
        """(vertices, material): a (3, 3) float32 array of triangle `index`'s corners, and its
        material index (None for the default material)."""
        v = np.empty((3, 3), dtype=np.float32)
        m = ctypes.c_uint32()
        if int(index) < 0:
            raise IndexError("triangle index %d is negative" % index)
        _check(_C.kdrt_scene_get_triangle(self._h, int(index), _f32p(v), ctypes.byref(m)))
        return v, (None if m.value == INVALID_ID else m.value)

    def _arrays(self):
        pos = _lib.f32p()
        idx = _lib.u32p()
        _check(_C.kdrt_scene_get_arrays(self._h, ctypes.byref(pos), ctypes.byref(idx)))
        info = self.info
        keep = _SceneRef(self._h)
        self._views.add(keep)
        addr_p = ctypes.cast(pos, ctypes.c_void_p).value
        addr_i = ctypes.cast(idx, ctypes.c_void_p).value
        return (_borrowed_array(addr_p, 3 * info.vertex_count, ctypes.c_float, np.float32,
                                (info.vertex_count, 3), keep),
                _borrowed_array(addr_i, 3 * info.triangle_count, ctypes.c_uint32, np.uint32,
                                (info.triangle_count, 3), keep))

    @property
    def positions(self):
        """The vertex positions, a read-only (V, 3) float32 view of the scene's own array (no
        copy); it keeps the scene alive. While it lives, add_mesh raises InvalidStateError."""
        return self._arrays()[0]

    @property
    def indices(self):
        """The triangles' vertex indices, a read-only (F, 3) uint32 view (see positions)."""
        return self._arrays()[1]


# ------------------------------------------------------------------------------------------
# Tree
# ------------------------------------------------------------------------------------------
Hits = collections.namedtuple("Hits", "t prim u v")
Hits.__doc__ = ("Closest hits of a batch: t (float32, inf on a miss), prim (int32 triangle "
                "index, -1 on a miss), barycentrics u, v (float32).")
Hit = collections.namedtuple("Hit", "t prim u v")

_BUILD_FIELDS = {"cost_traversal", "cost_intersect", "empty_bonus", "max_depth",
                 "min_leaf_size"}


def _ray_array(a, what):
    if not isinstance(a, np.ndarray):
        raise TypeError("%s must be a numpy.ndarray of float32 with shape (N, 3), not %s"
                        % (what, type(a).__name__))
    if a.dtype != np.float32:
        raise TypeError("%s must have dtype float32, not %s (ray arrays are never copied "
                        "implicitly: pass a.astype(np.float32))" % (what, a.dtype))
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError("%s must have shape (N, 3), got %s" % (what, a.shape))
    if not a.flags.c_contiguous:
        raise ValueError("%s must be C-contiguous (pass np.ascontiguousarray(%s))" % (what, what))
    return a


def _t_arg(value, n, what):
    """(pointer or None, scalar) for a tnear/tfar argument: a number or a (N,) float32 array."""
    if isinstance(value, np.ndarray) and value.ndim > 0:
        if value.dtype != np.float32:
            raise TypeError("%s must have dtype float32, not %s" % (what, value.dtype))
        if value.shape != (n,):
            raise ValueError("%s must be a number or have shape (%d,), got %s"
                             % (what, n, value.shape))
        if not value.flags.c_contiguous:
            raise ValueError("%s must be C-contiguous" % what)
        return _f32p(value), 0.0
    try:
        return None, float(value)
    except (TypeError, ValueError):
        raise TypeError("%s must be a number or a float32 array, not %s"
                        % (what, type(value).__name__)) from None


def _batch(origins, directions, tnear, tfar):
    o = _ray_array(origins, "origins")
    d = _ray_array(directions, "directions")
    if o.shape != d.shape:
        raise ValueError("origins and directions differ in shape: %s vs %s" % (o.shape, d.shape))
    n = o.shape[0]
    tn, tn_all = _t_arg(tnear, n, "tnear")
    tf, tf_all = _t_arg(tfar, n, "tfar")
    b = _lib.kdrt_ray_batch(n, _f32p(o), _f32p(d), tn, tf, tn_all, tf_all)
    return b, n


def _ray(origin, direction, tnear, tfar):
    r = _lib.kdrt_ray()
    r.org[:] = _vec3(origin, "origin").tolist()
    r.dir[:] = _vec3(direction, "direction").tolist()
    r.tnear = tnear
    r.tfar = tfar
    return r


class Tree(_Closable):
    """An SAH kD-tree over a scene's triangles (kdrt_tree). Tree.build() or Tree.load()."""

    def __init__(self, _handle):
        if not isinstance(_handle, _lib.tree_p) or not _handle:
            raise TypeError("use Tree.build() or Tree.load()")
        self._handle = _handle
        self._scene = None

    @classmethod
    def build(cls, scene, threads=0, progress=None, **options):
        """Build over all triangles of scene, which is then frozen (no more meshes). options:
        cost_traversal, cost_intersect, empty_bonus, max_depth, min_leaf_size (defaults from
        kdrt_build_options_init). progress(fraction) is called during the build, possibly from
        worker threads; returning True cancels it (CancelledError)."""
        if not isinstance(scene, Scene):
            raise TypeError("scene must be a kdrt.Scene, not %s" % type(scene).__name__)
        opts = _lib.kdrt_build_options()
        _C.kdrt_build_options_init(ctypes.byref(opts))
        for key, value in options.items():
            if key not in _BUILD_FIELDS:
                raise TypeError("Tree.build() got an unexpected option %r" % key)
            setattr(opts, key, value)
        opts.threads = int(threads)
        guard = _CallbackGuard()
        callback = None
        if progress is not None:
            def on_progress(user, fraction):
                return guard.call(progress, fraction)
            callback = _lib.progress_fn(on_progress)  # referenced until the call returns
            opts.progress = callback
        h = _lib.tree_p()
        status = _C.kdrt_tree_build(scene._h, ctypes.byref(opts), ctypes.byref(h))
        if guard.failed:
            if h:
                _C.kdrt_tree_release(h)
            guard.reraise()
        _check(status)
        return cls(h)

    @classmethod
    def load(cls, path):
        """Load a .kdtree file (memory-mapped, fully verified first) with its scene. Raises
        KdrtIOError, FormatError, VersionError, ChecksumError, UnsupportedError."""
        h = _lib.tree_p()
        _check(_C.kdrt_tree_load(os.fsencode(path), ctypes.byref(h)))
        return cls(h)

    def save(self, path):
        """Write the tree and its scene to path as a .kdtree file (atomically, by rename)."""
        _check(_C.kdrt_tree_save(self._h, os.fsencode(path)))

    @property
    def scene_hash(self):
        """kdrt_tree_scene_hash(): Scene.hash of the tree's scene."""
        h = ctypes.c_uint64()
        _check(_C.kdrt_tree_scene_hash(self._h, ctypes.byref(h)))
        return h.value

    @property
    def _h(self):
        if not self._handle:
            raise _closed("tree")
        return self._handle

    def close(self):
        """Drop this object's reference to the tree (and, with it, the tree's to its scene)."""
        h, self._handle = self._handle, None
        self._scene = None  # a Scene handed out by .scene holds its own reference
        if h:
            _C.kdrt_tree_release(h)

    def share(self):
        """Another Tree object owning its own reference to the same C tree (kdrt_tree_retain),
        e.g. for a worker that closes it independently."""
        _C.kdrt_tree_retain(self._h)
        return Tree(self._handle)

    def __repr__(self):
        if self.closed:
            return "<kdrt.Tree closed>"
        s = self.stats
        return "<kdrt.Tree %d nodes, %d leaves, depth %d>" % (s.node_count, s.leaf_count,
                                                             s.max_depth)

    @property
    def scene(self):
        """The scene this tree indexes (a Scene holding its own reference)."""
        if self._scene is None or self._scene.closed:
            h = _C.kdrt_tree_scene(self._h)
            _C.kdrt_scene_retain(h)
            self._scene = Scene(h)
        return self._scene

    @property
    def stats(self):
        """kdrt_tree_stats: node_count, leaf_count, max_depth, sah_cost, build_seconds, ..."""
        st = TreeStats()
        _check(_C.kdrt_tree_get_stats(self._h, ctypes.byref(st)))
        return st

    def intersect(self, origins, directions, tnear=0.0, tfar=math.inf, threads=0):
        """Closest hits of N rays: origins, directions (N, 3) float32 C-contiguous (not
        copied); tnear, tfar numbers or (N,) float32 arrays. Returns Hits(t, prim, u, v): t
        float32 (inf on a miss), prim int32 (-1 on a miss), u, v float32. threads: 0 = all
        cores. The GIL is released during the query."""
        b, n = _batch(origins, directions, tnear, tfar)
        t = np.empty(n, np.float32)
        prim = np.empty(n, np.int32)  # C writes uint32; KDRT_INVALID_ID reads back as -1
        u = np.empty(n, np.float32)
        v = np.empty(n, np.float32)
        if n:
            _check(_C.kdrt_tree_intersect_batch(self._h, ctypes.byref(b), t.ctypes.data,
                                                prim.ctypes.data, u.ctypes.data,
                                                v.ctypes.data, int(threads)))
        return Hits(t, prim, u, v)

    def occluded(self, origins, directions, tnear=0.0, tfar=math.inf, threads=0):
        """Any-hit test of N rays (arguments as intersect()); returns a bool array."""
        b, n = _batch(origins, directions, tnear, tfar)
        out = np.empty(n, np.uint8)
        if n:
            _check(_C.kdrt_tree_occluded_batch(self._h, ctypes.byref(b), out.ctypes.data,
                                               int(threads)))
        return out.view(np.bool_)

    def intersect_one(self, origin, direction, tnear=0.0, tfar=math.inf):
        """Closest hit of one ray: Hit(t, prim, u, v), prim -1 on a miss."""
        r = _ray(origin, direction, tnear, tfar)
        hit = _lib.kdrt_hit()
        _check(_C.kdrt_tree_intersect(self._h, ctypes.byref(r), ctypes.byref(hit)))
        return Hit(hit.t, -1 if hit.prim == INVALID_ID else hit.prim, hit.u, hit.v)

    def occluded_one(self, origin, direction, tnear=0.0, tfar=math.inf):
        """True if one ray hits anything in [tnear, tfar]."""
        r = _ray(origin, direction, tnear, tfar)
        occ = ctypes.c_int32()
        _check(_C.kdrt_tree_occluded(self._h, ctypes.byref(r), ctypes.byref(occ)))
        return bool(occ.value)


def verify_file(path):
    """Run every check of Tree.load() on a .kdtree file without keeping it; raises the same
    errors (FormatError, ChecksumError, ...) or returns None when the file is sound."""
    _check(_C.kdrt_tree_verify_file(os.fsencode(path)))


def file_info(path, json=False):
    """Verify a .kdtree file and describe it: text for people, or (json=True) a dict parsed
    from the library's JSON description."""
    flags = _lib.FILE_INFO_JSON if json else 0
    p = os.fsencode(path)
    needed = ctypes.c_size_t()
    _check(_C.kdrt_tree_file_info(p, flags, None, 0, ctypes.byref(needed)))
    buf = ctypes.create_string_buffer(needed.value)
    _check(_C.kdrt_tree_file_info(p, flags, ctypes.addressof(buf), needed.value,
                                  ctypes.byref(needed)))
    text = buf.value.decode("utf-8", "replace")
    if json:
        import json as _json
        return _json.loads(text)
    return text


# ------------------------------------------------------------------------------------------
# Camera
# ------------------------------------------------------------------------------------------
_DIRECTIONS = {"up": _lib.DIRECTION_UP, "down": _lib.DIRECTION_DOWN,
               "left": _lib.DIRECTION_LEFT, "right": _lib.DIRECTION_RIGHT}


def _direction(d):
    if isinstance(d, str):
        try:
            return _DIRECTIONS[d.lower()]
        except KeyError:
            raise ValueError("direction must be one of %s, not %r"
                             % (", ".join(_DIRECTIONS), d)) from None
    return int(d)


def _check_size(width, height):
    """Image sizes go to C as uint32: refuse what would wrap (2**33 would become 0)."""
    for v in (width, height):
        if int(v) < 0 or int(v) > 0xffffffff:
            raise InvalidArgumentError(_lib.ERR_INVALID_ARGUMENT,
                                       "camera: image size %dx%d out of range" % (int(width), int(height)))


class Camera(_Closable):
    """A pinhole camera (kdrt_camera): Camera(eye, look_at, up=(0, 1, 0), fov=45, width=640,
    height=480); fov is vertical, in degrees."""

    def __init__(self, eye=(0, 0, 1), look_at=(0, 0, 0), up=(0, 1, 0), fov=45.0, width=640,
                 height=480):
        self._handle = None
        h = _lib.camera_p()
        e, a, u = _vec3(eye, "eye"), _vec3(look_at, "look_at"), _vec3(up, "up")
        _check_size(width, height)
        _check(_C.kdrt_camera_create(_f32p(e), _f32p(a), _f32p(u), float(fov), int(width),
                                     int(height), ctypes.byref(h)))
        self._handle = h

    @property
    def _h(self):
        if not self._handle:
            raise _closed("camera")
        return self._handle

    def close(self):
        h, self._handle = self._handle, None
        if h:
            _C.kdrt_camera_release(h)

    def share(self):
        """Another Camera object owning a reference to the same C camera (kdrt_camera_retain):
        changes through one are seen by the other."""
        _C.kdrt_camera_retain(self._h)
        cam = Camera.__new__(Camera)
        cam._handle = self._handle
        return cam

    def __repr__(self):
        if self.closed:
            return "<kdrt.Camera closed>"
        eye, at, up = self.view
        return "<kdrt.Camera eye=%s look_at=%s fov=%g size=%dx%d>" % (
            eye.tolist(), at.tolist(), self.fov, self.width, self.height)

    def set_view(self, eye, look_at, up):
        e, a, u = _vec3(eye, "eye"), _vec3(look_at, "look_at"), _vec3(up, "up")
        _check(_C.kdrt_camera_set_view(self._h, _f32p(e), _f32p(a), _f32p(u)))

    @property
    def view(self):
        """(eye, look_at, up) as float32 arrays of 3."""
        e, a, u = (np.empty(3, np.float32) for _ in range(3))
        _check(_C.kdrt_camera_get_view(self._h, _f32p(e), _f32p(a), _f32p(u)))
        return e, a, u

    @property
    def lens(self):
        """(fov_degrees, width, height)."""
        fov, w, h = ctypes.c_float(), ctypes.c_uint32(), ctypes.c_uint32()
        _check(_C.kdrt_camera_get_lens(self._h, ctypes.byref(fov), ctypes.byref(w),
                                       ctypes.byref(h)))
        return fov.value, w.value, h.value

    @property
    def fov(self):
        return self.lens[0]

    @fov.setter
    def fov(self, degrees):
        _check(_C.kdrt_camera_set_fov(self._h, float(degrees)))

    @property
    def width(self):
        return self.lens[1]

    @property
    def height(self):
        return self.lens[2]

    def set_size(self, width, height):
        _check_size(width, height)
        _check(_C.kdrt_camera_set_size(self._h, int(width), int(height)))

    def tilt(self, direction, degrees):
        """Turn the view by degrees about the eye; direction "up", "down", "left", "right"."""
        _check(_C.kdrt_camera_tilt(self._h, _direction(direction), float(degrees)))

    def zoom(self, factor):
        """Divide the eye-to-look-at distance by factor (> 1 zooms in)."""
        _check(_C.kdrt_camera_zoom(self._h, float(factor)))

    def orbit(self, direction, degrees, centre=None):
        """Move the camera around centre (default: the look-at point) by degrees."""
        c = None if centre is None else _f32p(_vec3(centre, "centre"))
        _check(_C.kdrt_camera_orbit(self._h, c, _direction(direction), float(degrees)))

    def fit(self, bounds_min, bounds_max=None):
        """Look at the box (or the Scene's triangles) and move back until it is in view."""
        if isinstance(bounds_min, Scene):
            _check(_C.kdrt_camera_fit_scene(self._h, bounds_min._h))
            return
        lo, hi = _vec3(bounds_min, "bounds_min"), _vec3(bounds_max, "bounds_max")
        _check(_C.kdrt_camera_fit(self._h, _f32p(lo), _f32p(hi)))

    def fit_scene(self, scene):
        _check(_C.kdrt_camera_fit_scene(self._h, scene._h))

    def ray(self, x, y):
        """(origin, direction) float32 arrays of the primary ray through image point (x, y);
        pixel (i, j) has its centre at (i + 0.5, j + 0.5)."""
        r = _lib.kdrt_ray()
        _check(_C.kdrt_camera_ray(self._h, float(x), float(y), ctypes.byref(r)))
        return np.array(r.org, np.float32), np.array(r.dir, np.float32)

    def rays(self):
        """The primary rays through all pixel centres, row-major from the top-left:
        (origins, directions), each (height*width, 3) float32, directions of unit length.
        Computed in numpy from the view and lens with the pinhole model of kdrt.h (image plane
        at distance 1, half height tan(fov/2), half width that times width/height); agrees with
        ray() to float rounding."""
        eye, at, up = (x.astype(np.float64) for x in self.view)
        fov, w, h = self.lens
        f = at - eye
        f /= np.linalg.norm(f)
        r = np.cross(f, up / np.linalg.norm(up))
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        half_h = math.tan(math.radians(fov) / 2)
        half_w = half_h * w / h
        xs = (np.arange(w) + 0.5) * (2 * half_w / w) - half_w
        ys = half_h - (np.arange(h) + 0.5) * (2 * half_h / h)
        d = (f[None, None, :] + xs[None, :, None] * r[None, None, :]
             + ys[:, None, None] * u[None, None, :]).reshape(-1, 3)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.empty_like(d, dtype=np.float32)
        o[:] = eye
        return o, d.astype(np.float32)


# ------------------------------------------------------------------------------------------
# Rendering
# ------------------------------------------------------------------------------------------
class RenderOptions(_lib.kdrt_render_options):
    """kdrt_render_options starting from kdrt_render_options_init(); aa_mode accepts "off",
    "adaptive", "jitter", "uniform" and schedule "static", "dynamic", "guided"."""

    def __init__(self, **fields):
        super().__init__()
        _C.kdrt_render_options_init(ctypes.byref(self))
        for key, value in fields.items():
            _set_render_field(self, key, value, "RenderOptions")


def _set_render_field(opts, key, value, what):
    """Set one kdrt_render_options field, accepting the names of the enumerations."""
    if key == "aa_mode" and isinstance(value, str):
        value = _AA[value]
    elif key == "schedule" and isinstance(value, str):
        value = _SCHEDULES[value]
    elif key == "shadows":
        value = int(bool(value))
    _set_fields(opts, {key: value}, what)


_AA = {"off": _lib.AA_OFF, "adaptive": _lib.AA_ADAPTIVE, "jitter": _lib.AA_JITTER,
       "uniform": _lib.AA_UNIFORM}
_SCHEDULES = {"static": _lib.SCHEDULE_STATIC, "dynamic": _lib.SCHEDULE_DYNAMIC,
              "guided": _lib.SCHEDULE_GUIDED}


def _render_args(tree, camera, options, fields):
    if not isinstance(tree, Tree):
        raise TypeError("tree must be a kdrt.Tree, not %s" % type(tree).__name__)
    if not isinstance(camera, Camera):
        raise TypeError("camera must be a kdrt.Camera, not %s" % type(camera).__name__)
    if options is None:
        options = RenderOptions(**fields)
    elif fields:
        raise TypeError("pass either options or keyword options, not both")
    elif not isinstance(options, _lib.kdrt_render_options):
        raise TypeError("options must be a kdrt.RenderOptions")
    return options


def _with_progress(options, progress, call):
    """Run call(options) with progress(fraction) as the render's progress callback (on this
    thread; returning True cancels: CancelledError); an exception in it is re-raised here."""
    if progress is None:
        return _check(call(options))
    guard = _CallbackGuard()

    def on_progress(user, fraction):
        return guard.call(progress, fraction)
    o = type(options).from_buffer_copy(options)
    o.progress = _lib.progress_fn(on_progress)   # referenced by o until the call returns
    status = call(o)
    guard.reraise()
    return _check(status)


def render(tree, camera, options=None, return_stats=False, progress=None, **fields):
    """Render camera's image of tree's scene: an (height, width, 3) float32 array of linear RGB.
    Keyword fields (max_depth, shadows, aa_mode="adaptive", threads, seed, ...) or an options
    RenderOptions. With return_stats=True returns (image, RenderStats). progress(fraction), if
    given, is called on this thread about every 1 % and with 1.0 at the end; returning True
    stops the render (CancelledError)."""
    options = _render_args(tree, camera, options, fields)
    _, w, h = camera.lens
    image = np.empty((h, w, 3), np.float32)
    stats = RenderStats()
    _with_progress(options, progress, lambda o: _C.kdrt_render(
        tree._h, camera._h, ctypes.byref(o), image.ctypes.data, ctypes.byref(stats)))
    return (image, stats) if return_stats else image


def render_tile(tree, camera, x0, y0, width, height, options=None, return_stats=False,
                progress=None, **fields):
    """Render the sub-rectangle [x0, x0+width) x [y0, y0+height) of camera's image: an
    (height, width, 3) float32 array bit-identical to that region of render(). progress as in
    render()."""
    options = _render_args(tree, camera, options, fields)
    if width <= 0 or height <= 0:
        raise ValueError("tile width and height must be positive")
    image = np.empty((int(height), int(width), 3), np.float32)
    stats = RenderStats()
    _with_progress(options, progress, lambda o: _C.kdrt_render_tile(
        tree._h, camera._h, ctypes.byref(o), int(x0), int(y0), int(width), int(height),
        image.ctypes.data, ctypes.byref(stats)))
    return (image, stats) if return_stats else image


_IMAGE_FORMATS = {"auto": _lib.IMAGE_AUTO, "png": _lib.IMAGE_PNG, "ppm": _lib.IMAGE_PPM,
                  "pfm": _lib.IMAGE_PFM, "hdr": _lib.IMAGE_HDR}


def write_image(path, image, format="auto"):
    """Write an (H, W, 3) image of linear RGB (converted to float32 if needed) as PNG, PPM
    (8-bit sRGB), PFM (float) or HDR (Radiance RGBE, linear); format "auto" picks from the
    extension. An (H, W) array is written as grey."""
    a = np.asarray(image)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError("image must have shape (H, W, 3) or (H, W), got %s" % (a.shape,))
    if not np.issubdtype(a.dtype, np.number) and a.dtype != np.bool_:
        raise TypeError("image must be numeric, not %s" % a.dtype)
    a = np.ascontiguousarray(a, dtype=np.float32)
    try:
        fmt = _IMAGE_FORMATS[format.lower()] if isinstance(format, str) else int(format)
    except KeyError:
        raise ValueError("format must be one of %s" % ", ".join(_IMAGE_FORMATS)) from None
    _check(_C.kdrt_image_write(os.fsencode(path), a.ctypes.data, a.shape[1], a.shape[0], fmt))


def read_pfm(path):
    """Read a PFM file (as write_image writes it) into an (H, W, 3) float32 array."""
    with open(path, "rb") as fh:
        data = fh.read()
    parts = data.split(b"\n", 3)
    if len(parts) < 4 or parts[0].strip() not in (b"PF", b"Pf"):
        raise ValueError("%s is not a PFM file" % path)
    channels = 3 if parts[0].strip() == b"PF" else 1
    w, h = (int(x) for x in parts[1].split())
    scale = float(parts[2])
    dtype = "<f4" if scale < 0 else ">f4"
    pixels = np.frombuffer(parts[3], dtype=dtype, count=w * h * channels)
    img = pixels.reshape(h, w, channels)[::-1].astype(np.float32)
    return np.repeat(img, 3, axis=2) if channels == 1 else img


# ------------------------------------------------------------------------------------------
# Progressive render jobs
# ------------------------------------------------------------------------------------------
_INTERPOLATIONS = {"bilinear": _lib.INTERP_BILINEAR, "thesis": _lib.INTERP_THESIS}
_JOB_FIELDS = ("grid_spacing", "interpolation", "pieces_per_thread")


class JobOptions(_lib.kdrt_job_options):
    """kdrt_job_options starting from kdrt_job_options_init(): JobOptions(grid_spacing=16,
    interpolation="thesis", pieces_per_thread=4, threads=2, aa_mode="adaptive", ...). The three
    job fields are set on the job options; every other keyword is a field of the embedded render
    options (.render, as RenderOptions takes them). render= copies a whole RenderOptions first."""

    def __init__(self, render=None, **fields):
        super().__init__()
        _C.kdrt_job_options_init(ctypes.byref(self))
        if render is not None:
            if not isinstance(render, _lib.kdrt_render_options):
                raise TypeError("render must be a kdrt.RenderOptions, not %s"
                                % type(render).__name__)
            ctypes.memmove(ctypes.byref(self.render), ctypes.byref(render),
                           ctypes.sizeof(_lib.kdrt_render_options))
        self.update(**fields)

    def update(self, **fields):
        """Set fields in place (as the constructor takes them); returns self."""
        for key, value in fields.items():
            if key == "interpolation" and isinstance(value, str):
                try:
                    value = _INTERPOLATIONS[value.lower()]
                except KeyError:
                    raise ValueError("interpolation must be one of %s, not %r"
                                     % (", ".join(_INTERPOLATIONS), value)) from None
            if key in _JOB_FIELDS:
                setattr(self, key, value)
            else:
                _set_render_field(self.render, key, value, "JobOptions")
        return self

    def copy(self):
        out = JobOptions()
        ctypes.memmove(ctypes.byref(out), ctypes.byref(self), ctypes.sizeof(self))
        return out


def _job_options(options, fields):
    """A new JobOptions from options (None, JobOptions or RenderOptions) with fields applied."""
    if options is None:
        return JobOptions(**fields)
    if isinstance(options, _lib.kdrt_job_options):
        out = JobOptions()
        ctypes.memmove(ctypes.byref(out), ctypes.byref(options), ctypes.sizeof(out))
        return out.update(**fields)
    if isinstance(options, _lib.kdrt_render_options):
        return JobOptions(render=options, **fields)
    raise TypeError("options must be a kdrt.JobOptions or kdrt.RenderOptions, not %s"
                    % type(options).__name__)


class Progress:
    """What a Job's callback receives after each level of a frame: frame (1, then +1 per
    restart), level (0 = the coarsest grid), spacing (grid spacing; 1 = every pixel traced; 0 =
    the adaptive supersampling pass), final (True on the frame's full-quality image, its last
    report), width, height, pixels_traced and rays (so far in this frame), seconds (since the
    frame started), balance (busiest worker's tracing time / mean, 1 = even), and image: an
    (height, width, 3) float32 COPY of the level's interpolated image (the library's own buffer
    is valid only during the call), or None when the Job was created with images=False."""

    __slots__ = ("frame", "level", "spacing", "final", "width", "height", "pixels_traced",
                 "rays", "seconds", "balance", "image")

    def __init__(self, p, image):
        self.frame, self.level, self.spacing = p.frame, p.level, p.spacing
        self.final = bool(p.final)
        self.width, self.height = p.width, p.height
        self.pixels_traced, self.rays = p.pixels_traced, p.rays
        self.seconds, self.balance = p.seconds, p.balance
        self.image = image

    def __repr__(self):
        return ("Progress(frame=%d, level=%d, spacing=%d, final=%s, %dx%d, pixels_traced=%d, "
                "rays=%d, seconds=%.4f, balance=%.3f)"
                % (self.frame, self.level, self.spacing, self.final, self.width, self.height,
                   self.pixels_traced, self.rays, self.seconds, self.balance))


JobLevel = _lib.kdrt_job_level


class JobStats:
    """Statistics of a job's current or last frame (kdrt_job_stats): frame, threads,
    pixels_traced, render (RenderStats: ray counts and seconds so far), levels (a list of
    JobLevel: spacing, pixels, seconds, busy_max, busy_mean, predicted; one per finished level),
    status (the kdrt_status code) and state: "finished", "cancelled", "running" or, when the frame
    could not start, the status name."""

    __slots__ = ("frame", "threads", "status", "state", "pixels_traced", "render", "levels")

    def __init__(self, st):
        self.frame, self.threads, self.status = st.frame, st.threads, st.status
        self.state = {_lib.OK: "finished", _lib.ERR_CANCELLED: "cancelled",
                      _lib.ERR_INVALID_STATE: "running"}.get(st.status) or status_name(st.status)
        self.pixels_traced = st.pixels_traced
        self.render = RenderStats()
        ctypes.memmove(ctypes.byref(self.render), ctypes.byref(st.render),
                       ctypes.sizeof(self.render))
        self.levels = []
        for i in range(min(st.level_count, _lib.JOB_MAX_LEVELS)):
            lv = JobLevel()
            ctypes.memmove(ctypes.byref(lv), ctypes.byref(st.levels[i]), ctypes.sizeof(lv))
            self.levels.append(lv)

    @property
    def level_count(self):
        return len(self.levels)

    def to_dict(self):
        return {"frame": self.frame, "threads": self.threads, "status": self.status,
                "state": self.state, "pixels_traced": self.pixels_traced,
                "render": self.render.to_dict(), "levels": [lv.to_dict() for lv in self.levels]}

    def __repr__(self):
        return "JobStats(%r)" % (self.to_dict(),)


def _job_trampoline(callback, images, guard, inside):
    """The C callback of a Job. It references only what it needs (not the Job), so a Job
    without other references is destroyed when dropped. inside[0] is the id of the thread
    running the callback, so that Job methods can refuse what C forbids there."""

    def deliver(p):
        r = p.contents
        image = None
        if images:
            image = np.empty((r.height, r.width, 3), np.float32)
            ctypes.memmove(image.ctypes.data, r.rgb, image.nbytes)
        return callback(Progress(r, image))

    def trampoline(user, p):
        inside[0] = threading.get_ident()
        try:
            return guard.call(deliver, p)
        finally:
            inside[0] = None

    return _lib.job_fn(trampoline)


_LIVE_JOBS = weakref.WeakSet()


@atexit.register
def _close_live_jobs():
    # Worker threads must not call into an interpreter that is finalising.
    for job in list(_LIVE_JOBS):
        try:
            job.close()
        except Exception:
            pass


class Job(_Closable):
    """A progressive render job (kdrt_job): renders camera's image of tree's scene on its own
    worker threads, coarse grid first (every grid_spacing-th pixel traced, the rest
    interpolated), then finer levels down to every pixel; the last image of a frame is
    bit-identical to kdrt.render() with the same options.

        job = kdrt.Job(tree, camera, callback, grid_spacing=32, interpolation="bilinear",
                       threads=0, aa_mode="off", ...)     # or options=JobOptions(...)

    The call returns at once. callback(progress) is called after each level with a Progress, on
    one of the job's worker threads (never the caller's, never two at once); returning True
    cancels the frame. An exception raised by the callback cancels the frame too and is
    re-raised by the next wait() (or restart()). Inside the callback, cancel(), image() and
    stats work; wait(), restart() and close() raise InvalidStateError. images=False leaves
    Progress.image None (no per-level copy).

    wait() returns True when the frame was rendered completely and False when it was cancelled.
    close() (or the end of a `with` block, or garbage collection) cancels and frees the job."""

    def __init__(self, tree, camera, callback=None, options=None, images=True, **fields):
        self._handle = None
        self._cfunc = None
        if not isinstance(tree, Tree):
            raise TypeError("tree must be a kdrt.Tree, not %s" % type(tree).__name__)
        if not isinstance(camera, Camera):
            raise TypeError("camera must be a kdrt.Camera, not %s" % type(camera).__name__)
        if callback is not None and not callable(callback):
            raise TypeError("callback must be callable or None, not %s"
                            % type(callback).__name__)
        opts = _job_options(options, fields)
        self._guard = _CallbackGuard()
        self._inside = [None]
        cfunc = _lib.job_fn()  # NULL: no callback
        if callback is not None:
            cfunc = _job_trampoline(callback, bool(images), self._guard, self._inside)
        _, w, h = camera.lens
        handle = _lib.job_p()
        # The C function object must outlive the C job: it is kept on self until close().
        self._cfunc = cfunc
        _check(_C.kdrt_job_start(tree._h, camera._h, ctypes.byref(opts), cfunc, None,
                                 ctypes.byref(handle)))
        self._handle = handle
        self._options = opts
        self._size = (w, h)
        _LIVE_JOBS.add(self)

    @classmethod
    def start(cls, tree, camera, callback=None, options=None, **fields):
        """The same as Job(tree, camera, callback, options, **fields)."""
        return cls(tree, camera, callback, options, **fields)

    # -- lifetime ----------------------------------------------------------------------
    @property
    def _h(self):
        if not self._handle:
            raise _closed("job")
        return self._handle

    def _refuse_in_callback(self, what):
        if self._inside[0] is not None and self._inside[0] == threading.get_ident():
            raise InvalidStateError(_lib.ERR_INVALID_STATE,
                                    "Job.%s: called from the job's callback" % what)

    def close(self):
        """Cancel the frame, stop the worker threads and free the job (waits for a running
        callback to return). Safe to call twice; InvalidStateError from the callback. An
        exception the callback raised and no wait() re-raised is dropped."""
        self._refuse_in_callback("close")
        h = self._handle
        if h:
            _C.kdrt_job_destroy(h)  # the GIL is released: a running callback can finish
            self._handle = None
        self._cfunc = None
        _LIVE_JOBS.discard(self)

    def __del__(self):
        try:
            if self._handle and self._inside[0] == threading.get_ident():
                # Dropped by its own callback: C cannot destroy a job from its callback, so
                # another thread does it once the callback has returned.
                h, cfunc, self._handle = self._handle, self._cfunc, None
                threading.Thread(target=lambda: (_C.kdrt_job_destroy(h), cfunc),
                                 daemon=True).start()
                return
            self.close()
        except Exception:
            pass

    def __repr__(self):
        if self.closed:
            return "<kdrt.Job closed>"
        return "<kdrt.Job %dx%d, %s>" % (self._size[0], self._size[1],
                                         "running" if self.running else "idle")

    # -- frames ------------------------------------------------------------------------
    def cancel(self):
        """Ask the current frame to stop and return at once (wait() waits for it). No further
        callbacks are made for the frame. Allowed from the callback."""
        _C.kdrt_job_cancel(self._h)

    def wait(self):
        """Block (with the GIL released) until the current frame has finished or stopped.
        Returns True when it was rendered completely, False when it was cancelled (cancel(), a
        callback returning True, restart()). Re-raises an exception the frame's callback
        raised; raises the error when the frame could not start."""
        self._refuse_in_callback("wait")
        status = _C.kdrt_job_wait(self._h)
        self._guard.reraise()
        if status == _lib.OK:
            return True
        if status == _lib.ERR_CANCELLED:
            return False
        raise _error(status)

    def restart(self, camera=None, options=None, **fields):
        """Cancel the current frame, wait for it to stop and start a new one (frame number + 1).
        camera: a new Camera (copied; the size may change), or None to keep the previous one.
        options / keyword fields: as for Job(); keywords are applied over the job's current
        options (restart(grid_spacing=8) changes only that). The thread count cannot change.
        If the stopped frame's callback raised, that exception is raised here and no new frame
        starts (call restart() again)."""
        self._refuse_in_callback("restart")
        h = self._h
        if camera is not None and not isinstance(camera, Camera):
            raise TypeError("camera must be a kdrt.Camera or None, not %s"
                            % type(camera).__name__)
        opts = None
        if options is not None or fields:
            base = self._options if options is None else options
            threads = self._options.render.threads
            opts = _job_options(base, fields)
            if "threads" in fields and int(fields["threads"]) != threads:
                raise ValueError("Job.restart: the thread count is fixed when the job starts "
                                 "(%d); use a new Job" % threads)
            opts.render.threads = threads
        size = self._size if camera is None else camera.lens[1:]
        _C.kdrt_job_cancel(h)
        _C.kdrt_job_wait(h)
        self._guard.reraise()
        status = _C.kdrt_job_restart(h, None if camera is None else camera._h,
                                     None if opts is None else ctypes.byref(opts))
        if status != _lib.ERR_INVALID_ARGUMENT:
            # Rejected options leave the job as it was; any later failure has installed the
            # camera already (copy_image then refuses: no image of the new frame yet).
            self._size = tuple(size)
            if opts is not None:
                self._options = opts
        _check(status)

    @property
    def running(self):
        """True while the current frame is being rendered."""
        st = _lib.kdrt_job_stats()
        status = _C.kdrt_job_get_stats(self._h, ctypes.byref(st))
        if status == _lib.ERR_INVALID_STATE:
            return True
        _check(status)
        return st.status == _lib.ERR_INVALID_STATE  # read from the callback: still running

    @property
    def options(self):
        """A copy of the job's current JobOptions."""
        return self._options.copy()

    def image(self):
        """A copy of the most recently reported image of the current frame, (height, width, 3)
        float32. Allowed when the job is idle (after wait()) and from the callback; raises
        InvalidStateError while it runs or before its first report."""
        cw, ch = ctypes.c_uint32(), ctypes.c_uint32()
        _check(_C.kdrt_job_copy_image(self._h, None, ctypes.byref(cw), ctypes.byref(ch)))
        img = np.empty((ch.value, cw.value, 3), np.float32)
        _check(_C.kdrt_job_copy_image(self._h, img.ctypes.data, None, None))
        return img

    @property
    def stats(self):
        """JobStats of the current or last frame. Allowed when idle and from the callback;
        InvalidStateError while the job runs."""
        st = _lib.kdrt_job_stats()
        _check(_C.kdrt_job_get_stats(self._h, ctypes.byref(st)))
        return JobStats(st)
