"""The example in bindings/python/README.md runs as written (with the shared scene path)."""
import os
import re

from conftest import SOURCE_ROOT, scene_path


def test_readme_example(tmp_path, monkeypatch):
    with open(os.path.join(SOURCE_ROOT, "bindings", "python", "README.md")) as f:
        code = re.search(r"```python\n(.*?)```", f.read(), re.S).group(1)
    bunny = scene_path("stanford-bunny.obj")
    code = code.replace("../shared/scenes/stanford-bunny.obj", bunny)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    for name in ("bunny-rays.png", "bunny.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
