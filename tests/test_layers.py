"""The layers of docs/architecture.md hold: pyproject's import-linter contracts are kept, every
module of controller/, drivers/ and sim/ (smactl.controller, ...) sits in a layer, and the checker
does see this tree's imports (a contract that contradicts them is reported broken)."""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import tomllib

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
ROOTS = ("controller", "drivers", "sim")


def _lint_imports(*args: str) -> subprocess.CompletedProcess[str]:
    """`lint-imports` on this tree (PYTHONPATH first, so a shared venv's copy is not analysed)."""
    exe = shutil.which("lint-imports", path=str(pathlib.Path(sys.executable).parent))
    assert exe is not None, "lint-imports (PyPI import-linter) is not installed in this venv"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([exe, "--no-cache", *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=120, check=False)


def _contracts() -> list[dict]:
    data = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    return data["tool"]["importlinter"]["contracts"]


def _layer_modules() -> set[str]:
    """Every module name a layer of the layers contract lists (optional ones included)."""
    (layers,) = [c for c in _contracts() if c["id"] == "layers"]
    out = set()
    for layer in layers["layers"]:
        for part in layer.replace("|", ":").split(":"):
            out.add(part.strip().strip("()"))
    return out


def _modules() -> dict[str, pathlib.Path]:
    out = {}
    for root in ROOTS:
        for path in (REPO / root).rglob("*.py"):
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out["smactl." + ".".join(parts)] = path
    return out


def test_the_import_contracts_are_kept() -> None:
    result = _lint_imports()
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert "0 broken" in result.stdout


def test_every_module_sits_in_a_layer() -> None:
    """A new module outside every layer would be checked by nothing: list it (pyproject)."""
    listed = _layer_modules()
    missing = []
    for name, path in sorted(_modules().items()):
        if any(name == m or name.startswith(m + ".") for m in listed):
            continue
        # a package above the layers (controller, controller.runtime, ...) may only be empty
        if path.name == "__init__.py" and "import" not in path.read_text(encoding="utf-8"):
            continue
        missing.append(name)
    assert not missing, f"modules in no layer of pyproject's layers contract: {missing}"


def test_a_contract_against_the_code_is_reported_broken(tmp_path: pathlib.Path) -> None:
    """The checker sees this tree: core placed above the cycle, and the config parser above the
    safety section (a module only this layout has), contradict their imports, and the report
    names them (so a kept contract means something)."""
    config = tmp_path / "contracts.ini"
    config.write_text(
        "[importlinter]\nroot_packages =\n    smactl\n\n"
        "[importlinter:contract:upside-down]\nname = core above runtime\ntype = layers\n"
        "layers =\n    smactl.controller.core\n    smactl.controller.runtime.cycle\n"
        "    smactl.controller.config.configfile\n    smactl.controller.runtime.safety_config\n",
        encoding="utf-8")
    result = _lint_imports(str(config))
    assert result.returncode == 1, result.stdout[-4000:]
    assert "smactl.controller.runtime.cycle -> smactl.controller.core" in result.stdout
    assert ("smactl.controller.runtime.safety_config -> smactl.controller.config.configfile"
            in result.stdout)


@pytest.mark.parametrize("contract", [c["id"] for c in _contracts()])
def test_each_contract_has_a_name_and_is_checked(contract: str) -> None:
    result = _lint_imports("--contract", contract)
    assert result.returncode == 0, result.stdout[-4000:]
    assert "1 kept, 0 broken" in result.stdout
