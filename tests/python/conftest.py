"""pytest setup for the kdrt Python bindings.

Finds the package (bindings/python) and library ($KDRT_LIBRARY, else $KDRT_BUILD_ROOT/lib, else
the package's own lookup), and counts every call made through the ctypes table so that
test_zz_coverage.py can check that the test suite exercises every public C function.
"""
import collections
import glob
import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE_ROOT = os.environ.get("KDRT_SOURCE_ROOT") or os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(SOURCE_ROOT, "bindings", "python"))
if not os.environ.get("KDRT_LIBRARY") and os.environ.get("KDRT_BUILD_ROOT"):
    candidate = os.path.join(os.environ["KDRT_BUILD_ROOT"], "lib", "libkdrt.so")
    if os.path.exists(candidate):
        os.environ["KDRT_LIBRARY"] = candidate

import kdrt  # noqa: E402,F401  # loads the library before the table is wrapped
from kdrt import _lib  # noqa: E402

CALLS = collections.Counter()


class _Counting:
    """Forwards to a ctypes function and counts the call."""

    def __init__(self, name, fn):
        self.name, self.fn = name, fn
        self.__name__ = name

    def __call__(self, *args):
        CALLS[self.name] += 1
        return self.fn(*args)


for _name, _args, _res in _lib.FUNCTIONS:
    setattr(_lib.C, _name, _Counting(_name, getattr(_lib.C, _name)))

COLLECTED_MODULES = set()
DESELECTED = []


def pytest_deselected(items):
    DESELECTED.extend(items)


def pytest_collection_finish(session):
    for item in session.items:
        COLLECTED_MODULES.add(os.path.basename(str(item.fspath)))


def all_modules_collected():
    """True when the session runs every test of this directory (no file left out, no -k)."""
    mine = {os.path.basename(p) for p in glob.glob(os.path.join(HERE, "test_*.py"))}
    return mine <= COLLECTED_MODULES and not DESELECTED


def scenes_dir():
    d = os.environ.get("KDRT_SCENES") or os.path.join(SOURCE_ROOT, "..", "shared", "scenes")
    return d if os.path.isdir(d) else None


def scene_path(name):
    """Path of a shared test scene, or pytest.skip() with a message when it is absent."""
    d = scenes_dir()
    if d is None:
        pytest.skip("shared scenes folder ../shared/scenes not found (set KDRT_SCENES)")
    p = os.path.join(d, name)
    if not os.path.exists(p):
        pytest.skip("shared scene %s not found" % p)
    return p
