"""Every C function of the ctypes table was called by the tests that ran before this one.

Runs last (pytest orders modules by name) and only when the whole directory was collected;
conftest.py counts the calls. test_abi.py checks statically that each function has a wrapper
used by some test; this checks that the calls really happened."""
import pytest

from kdrt import _lib
import conftest


def test_every_table_function_was_called():
    if not conftest.all_modules_collected():
        pytest.skip("only meaningful when every test module of tests/python runs")
    never = [name for name, _, _ in _lib.FUNCTIONS
             if conftest.CALLS[name] == 0 and name not in _lib.C.missing]
    assert never == [], "no test called: " + ", ".join(never)
