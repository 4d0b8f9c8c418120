"""The ctypes table and structs match include/kdrt.h; the library, its version and statuses."""
import ctypes
import os
import re
import shutil
import subprocess

import pytest

import kdrt
from kdrt import _lib
from conftest import SOURCE_ROOT, HERE

HEADER = os.path.join(SOURCE_ROOT, "include", "kdrt.h")


def header_text():
    with open(HEADER) as f:
        return f.read()


def test_table_covers_every_kdrt_api_function():
    declared = _lib.header_functions(header_text())
    assert len(declared) > 30, "parsing kdrt.h found too few KDRT_API functions"
    table = [name for name, _, _ in _lib.FUNCTIONS]
    assert len(table) == len(set(table)), "duplicate entries in the ctypes table"
    assert sorted(set(declared) - set(table)) == [], "declared in kdrt.h but not in the table"
    assert sorted(set(table) - set(declared)) == [], "in the table but not declared in kdrt.h"


def test_header_parser_matches_check_exports_rule():
    # The parser ignores comments and #define lines: KDRT_API appears in both.
    text = "#define KDRT_API __attribute__((x))\n/** KDRT_API kdrt_not_this(void); */\n" \
           "KDRT_API const char *kdrt_a(void);\nKDRT_API kdrt_status kdrt_b(int x,\n int y);\n"
    assert _lib.header_functions(text) == ["kdrt_a", "kdrt_b"]


def test_library_exports_every_table_function():
    assert _lib.C.missing == (), "%s lacks %s" % (kdrt.library_path(), ", ".join(_lib.C.missing))


def _wrapper_names():
    """C function -> the Python names whose use in a test exercises it (for the static check;
    test_zz_coverage.py also checks at run time that each C function was actually called)."""
    return {
        "kdrt_version_string": ["version_string"], "kdrt_version_number": ["version()"],
        "kdrt_status_name": ["status_name"], "kdrt_status_string": ["status_string"],
        "kdrt_last_error": ["last_error"], "kdrt_material_init": ["Material("],
        "kdrt_light_init": ["Light("], "kdrt_load_options_init": ["Scene.load"],
        "kdrt_scene_load": ["Scene.load"], "kdrt_scene_create": ["Scene.create"],
        "kdrt_scene_retain": ["scene.share()", ".positions"], "kdrt_scene_release": [".close()"],
        "kdrt_scene_add_mesh": ["add_mesh"], "kdrt_scene_add_material": ["add_material"],
        "kdrt_scene_add_light": ["add_light"], "kdrt_scene_remove_light": ["remove_light"],
        "kdrt_scene_get_info": [".info"], "kdrt_scene_get_material": [".material("],
        "kdrt_scene_material_name": ["material_name"],
        "kdrt_scene_set_material": ["set_material"],
        "kdrt_scene_set_default_material": ["default_material = "],
        "kdrt_scene_get_default_material": [".default_material"], "kdrt_scene_get_light": [".light("],
        "kdrt_scene_get_triangle": [".triangle("], "kdrt_scene_get_arrays": [".indices"],
        "kdrt_build_options_init": ["Tree.build"], "kdrt_tree_build": ["Tree.build"],
        "kdrt_tree_retain": ["tree.share()"], "kdrt_tree_release": [".close()"],
        "kdrt_tree_scene": [".scene"], "kdrt_tree_get_stats": [".stats"],
        "kdrt_tree_intersect": ["intersect_one"], "kdrt_tree_occluded": ["occluded_one"],
        "kdrt_tree_intersect_batch": [".intersect("],
        "kdrt_tree_occluded_batch": [".occluded("],
        "kdrt_camera_create": ["Camera("], "kdrt_camera_retain": ["cam.share()"],
        "kdrt_camera_release": [".close()"], "kdrt_camera_set_view": ["set_view"],
        "kdrt_camera_set_fov": [".fov ="], "kdrt_camera_set_size": ["set_size"],
        "kdrt_camera_get_view": [".view"], "kdrt_camera_get_lens": [".lens"],
        "kdrt_camera_tilt": [".tilt("], "kdrt_camera_zoom": [".zoom("],
        "kdrt_camera_orbit": [".orbit("], "kdrt_camera_fit": [".fit("],
        "kdrt_camera_fit_scene": ["fit_scene"], "kdrt_camera_ray": [".ray("],
        "kdrt_render_options_init": ["RenderOptions("], "kdrt_render": ["render("],
        "kdrt_render_tile": ["render_tile"], "kdrt_image_write": ["write_image"],
        "kdrt_tree_save": [".save("], "kdrt_tree_load": ["Tree.load"],
        "kdrt_tree_verify_file": ["verify_file"], "kdrt_tree_file_info": ["file_info"],
        "kdrt_scene_hash": [".hash"], "kdrt_tree_scene_hash": ["scene_hash"],
        "kdrt_job_options_init": ["JobOptions(", "kdrt.Job("], "kdrt_job_start": ["kdrt.Job("],
        "kdrt_job_restart": [".restart("], "kdrt_job_cancel": [".cancel()"],
        "kdrt_job_wait": [".wait()"], "kdrt_job_copy_image": [".image()"],
        "kdrt_job_get_stats": [".stats", ".running"], "kdrt_job_destroy": [".close()"],
    }


def test_every_function_has_a_wrapper_used_by_the_tests():
    mapping = _wrapper_names()
    tests = ""
    for name in sorted(os.listdir(HERE)):
        if name.startswith("test_") and name.endswith(".py"):
            with open(os.path.join(HERE, name)) as f:
                text = f.read()
            if name == "test_abi.py":  # not the mapping itself
                text = text[:text.index("def _wrapper_names")] + text[text.index("def test_every"):]
            tests += text
    for name, _, _ in _lib.FUNCTIONS:
        assert name in mapping, "no Python wrapper recorded for %s" % name
        assert any(w in tests for w in mapping[name]), \
            "no test uses %s (the wrapper of %s)" % (mapping[name], name)


def test_struct_sizes():
    # Pinned sizes (LP64); tests/unit/test_status.c pins the same ABI from C.
    for name, size in _lib.STRUCT_SIZES.items():
        assert ctypes.sizeof(getattr(_lib, name)) == size, name
    assert ctypes.sizeof(_lib.kdrt_ray) == 32
    assert ctypes.sizeof(_lib.kdrt_hit) == 16
    assert ctypes.sizeof(_lib.kdrt_status) == 4
    # every public struct of the header is mirrored
    declared = set(re.findall(r"typedef struct (kdrt_\w+) \{", header_text()))
    assert sorted(declared - set(_lib.STRUCT_SIZES)) == []


def test_struct_sizes_match_the_c_unit_test():
    """The sizes tests/unit/test_status.c asserts (test_struct_sizes) hold for the mirrors."""
    path = os.path.join(SOURCE_ROOT, "tests", "unit", "test_status.c")
    if not os.path.exists(path):
        pytest.skip("tests/unit/test_status.c not found")
    with open(path) as f:
        text = f.read()
    pairs = re.findall(r"assert_int_equal\(sizeof\((kdrt_\w+)\),\s*([^;]+)\);", text)
    assert len(pairs) >= 5, "no struct size assertions found in test_status.c"
    for name, expr in pairs:
        expr = expr.replace("sizeof(void *)", str(ctypes.sizeof(ctypes.c_void_p)))
        assert re.fullmatch(r"[\d\s+*()]+", expr), expr
        assert ctypes.sizeof(getattr(_lib, name)) == eval(expr), name


def test_struct_layout_matches_c_compiler(tmp_path):
    """Compile a C program printing sizeof/offsetof of every mirrored field and compare."""
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler to check struct layouts against")
    lines = ['#include <stddef.h>', '#include <stdio.h>', '#include "kdrt.h"', 'int main(void) {']
    expect = []
    for name in _lib.STRUCT_SIZES:
        cls = getattr(_lib, name)
        lines.append('printf("%%zu\\n", sizeof(%s));' % name)
        expect.append(ctypes.sizeof(cls))
        for field, _ in cls._fields_:
            lines.append('printf("%%zu\\n", offsetof(%s, %s));' % (name, field))
            expect.append(getattr(cls, field).offset)
    lines.append("return 0; }")
    src = tmp_path / "layout.c"
    src.write_text("\n".join(lines))
    exe = tmp_path / "layout"
    subprocess.run([cc, "-std=c99", "-I", os.path.join(SOURCE_ROOT, "include"), str(src), "-o",
                    str(exe)], check=True)
    got = [int(x) for x in subprocess.run([str(exe)], check=True, capture_output=True,
                                          text=True).stdout.split()]
    assert got == expect


def test_version():
    assert kdrt.version()[0] == _lib.BINDING_VERSION[0]
    assert kdrt.version_string() == "%d.%d.%d" % kdrt.version()
    assert os.path.exists(kdrt.library_path()) or kdrt.library_path().startswith("libkdrt")


def test_version_mismatch_is_an_import_error(monkeypatch):
    monkeypatch.setattr(_lib, "BINDING_VERSION", (_lib.BINDING_VERSION[0] + 1, 0, 0))
    monkeypatch.setenv("KDRT_LIBRARY", kdrt.library_path())
    saved = {n: getattr(_lib.C, n) for n, _, _ in _lib.FUNCTIONS}
    saved_path = _lib.C.path
    try:
        with pytest.raises(ImportError, match="major version"):
            _lib.load()
    finally:
        for n, f in saved.items():
            setattr(_lib.C, n, f)
        _lib.C.path = saved_path


def test_missing_library_is_an_import_error(monkeypatch, tmp_path):
    monkeypatch.setenv("KDRT_LIBRARY", str(tmp_path / "nonexistent.so"))
    saved = {n: getattr(_lib.C, n) for n, _, _ in _lib.FUNCTIONS}
    saved_path = _lib.C.path
    try:
        with pytest.raises(ImportError, match="KDRT_LIBRARY"):
            _lib.load()
    finally:
        for n, f in saved.items():
            setattr(_lib.C, n, f)
        _lib.C.path = saved_path


def test_status_names_and_strings():
    assert kdrt.status_name(0) == "KDRT_OK"
    assert kdrt.status_name(-4) == "KDRT_ERR_PARSE"
    assert kdrt.status_string(-2) == "out of memory"
    assert kdrt.status_name(-999) == "KDRT_UNKNOWN_STATUS"


ALL_ERRORS = [
    (-1, kdrt.InvalidArgumentError, ValueError), (-2, kdrt.OutOfMemoryError, MemoryError),
    (-3, kdrt.KdrtIOError, OSError), (-4, kdrt.ParseError, None), (-5, kdrt.FormatError, None),
    (-6, kdrt.VersionError, None), (-7, kdrt.ChecksumError, None),
    (-8, kdrt.CancelledError, None), (-9, kdrt.UnsupportedError, NotImplementedError),
    (-10, kdrt.InvalidStateError, None), (-11, kdrt.LimitError, None),
    (-12, kdrt.InternalError, None),
]


@pytest.mark.parametrize("status,cls,builtin", ALL_ERRORS)
def test_every_status_has_an_exception_class(status, cls, builtin):
    e = kdrt._error(status)
    assert type(e) is cls
    assert isinstance(e, kdrt.KdrtError)
    if builtin is not None:
        assert isinstance(e, builtin)
    assert e.status == status
    assert e.status_name == kdrt.status_name(status)
    assert str(e)  # the C detail, or the status description when there is none


def test_exception_carries_the_c_message():
    with pytest.raises(kdrt.InvalidArgumentError) as info:
        kdrt.Scene.create().remove_light(7)
    assert "7" in str(info.value)
    assert kdrt.last_error() == info.value.message
    assert info.value.status_name == "KDRT_ERR_INVALID_ARGUMENT"


def test_library_lookup_next_to_package(monkeypatch, tmp_path):
    """Without KDRT_LIBRARY, a libkdrt.so beside the package wins over the system."""
    pkg = os.path.dirname(kdrt.__file__)
    monkeypatch.delenv("KDRT_LIBRARY", raising=False)
    candidates = list(_lib._candidates())
    beside = [c for c in candidates if c.startswith(pkg)]
    if os.path.exists(os.path.join(pkg, "libkdrt.so")):
        assert candidates[0] == os.path.join(pkg, "libkdrt.so")
    else:
        assert beside == []
    assert candidates[-1] == "libkdrt.so.%d" % _lib.BINDING_VERSION[0]
    monkeypatch.setenv("KDRT_LIBRARY", str(tmp_path))
    assert list(_lib._candidates()) == [str(tmp_path / "libkdrt.so")]
