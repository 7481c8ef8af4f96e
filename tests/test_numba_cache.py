"""``encoders/_numba_cache.py`` keys the cache by the sources of every package beside ``encoders`` without
naming them (the layering: encoders knows nothing of the layers above it)."""
import importlib.util
import shutil
from pathlib import Path

import encoders._numba_cache as nc

SRC = Path(nc.__file__)


def _load(root: Path):
    spec = importlib.util.spec_from_file_location("_nc_copy", root / "encoders" / "_numba_cache.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)   # NUMBA_CACHE_DIR is already set in the test session: nothing else happens
    return mod


def test_the_module_names_no_upper_layer():
    code = SRC.read_text()
    body = code[code.index('"""', 3) + 3:]   # after the docstring
    for name in ("snn", "tasks", "hw"):   # ("mahowald" names the cache folder, the project)
        assert f'"{name}"' not in body and f"'{name}'" not in body, name


def test_any_package_beside_encoders_changes_the_key(tmp_path):
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    for pkg in ("encoders", "upper", "other"):
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    shutil.copy(SRC, tmp_path / "encoders" / "_numba_cache.py")
    (tmp_path / "upper" / "kernels.py").write_text("X = 1\n")
    (tmp_path / "notapkg").mkdir()                      # a folder without __init__.py is not a package
    (tmp_path / "notapkg" / "script.py").write_text("Y = 1\n")
    mod = _load(tmp_path)
    h0 = mod.source_hash()
    (tmp_path / "notapkg" / "script.py").write_text("Y = 2\n")
    assert mod.source_hash() == h0
    (tmp_path / "upper" / "kernels.py").write_text("X = 2\n")
    h1 = mod.source_hash()
    assert h1 != h0
    (tmp_path / "other" / "new.py").write_text("Z = 0\n")
    assert mod.source_hash() not in (h0, h1)
