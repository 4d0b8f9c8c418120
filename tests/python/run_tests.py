"""Run the Python binding tests (the meson test 'python'): pytest over this directory.

Exits 77 (meson's "skipped") with a message when numpy or pytest is not installed, so a machine
without them reports SKIP rather than FAIL. Extra arguments go to pytest."""
import os
import sys

missing = []
for module in ("numpy", "pytest"):
    try:
        __import__(module)
    except ImportError:
        missing.append(module)
if missing:
    print("SKIP: the Python binding tests need %s for %s (pip install numpy pytest, or the "
          "python3-numpy and python3-pytest packages)" % (" and ".join(missing), sys.executable))
    sys.exit(77)

import pytest  # noqa: E402

here = os.path.dirname(os.path.abspath(__file__))
sys.exit(pytest.main([here, "-q", "-rs", "-p", "no:cacheprovider"] + sys.argv[1:]))
