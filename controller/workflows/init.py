"""``smactl init DIR``: the shipped configs copied out of the installed package into a folder.

An installed smactl keeps its defaults inside site-packages (`controller.config.shipped`), a
place a user should neither edit nor write logs into. `init_folder` copies them to a folder of
the user's: the daemon configs and the files they name (config/*.yaml, the HRNN model), the
Foxglove layout, the udev rule, and the systemd unit filled in for this installation, plus an
empty DIR/logs where the copied sim.yaml's ``log.folder: logs`` points.

The unit is shipped as a working example for a lab PC layout (/opt/smactl/.venv, config in
/etc/smactl); `unit_text` fills in the absolute path of this installation's ``smactl`` and of
the copied hardware.yaml instead. A folder under /home (or /root) is then read by the service,
so ``ProtectHome=yes`` becomes ``ProtectHome=read-only`` for that unit (and only then).

It refuses to overwrite an existing file unless `force` (`InitError` naming the file).
"""

from __future__ import annotations

import os
import pathlib
import shutil
import sys
from dataclasses import dataclass

from smactl.controller.config import shipped

UNIT_FILE = "smactl.service"
RULES_FILE = "99-smactl.rules"
SHIPPED_SMACTL = "/opt/smactl/.venv/bin/smactl"
SHIPPED_CONFIG = "/etc/smactl/smactl.yaml"
UNIT_CONFIG = "hardware.yaml"  # the config the unit runs
HOME_ROOTS = (pathlib.Path("/home"), pathlib.Path("/root"), pathlib.Path("/run/user"))


class InitError(ValueError):
    """A file init would overwrite, or a destination it cannot write (exit 2)."""


@dataclass(frozen=True)
class InitResult:
    folder: pathlib.Path
    written: tuple[pathlib.Path, ...]
    logs: pathlib.Path
    smactl: pathlib.Path

    @property
    def unit(self) -> pathlib.Path:
        return self.folder / UNIT_FILE

    @property
    def rules(self) -> pathlib.Path:
        return self.folder / RULES_FILE


def shipped_files() -> list[pathlib.Path]:
    """The shipped files init copies: configs, the model, the layout, the unit and the rule."""
    data = shipped.data_dir()
    names = sorted(p.name for p in data.iterdir()
                   if p.is_file() and p.suffix in (".yaml", ".json", ".service", ".rules"))
    return [data / n for n in names]


def smactl_executable() -> pathlib.Path:
    """The ``smactl`` script of this installation (beside its Python), else the one on PATH."""
    beside = pathlib.Path(sys.executable).parent / "smactl"
    if beside.is_file():
        return beside.absolute()
    found = shutil.which("smactl")
    return pathlib.Path(found).absolute() if found else beside.absolute()


def _under_home(*paths: pathlib.Path) -> bool:
    return any(p.is_relative_to(root) for p in paths for root in HOME_ROOTS)


def unit_text(template: str, smactl: pathlib.Path, config: pathlib.Path) -> str:
    """The shipped unit with this installation's smactl and config in ExecStart=."""
    if SHIPPED_SMACTL not in template or SHIPPED_CONFIG not in template:
        raise InitError(f"{UNIT_FILE}: the shipped unit has no ExecStart= with "
                        f"{SHIPPED_SMACTL} and {SHIPPED_CONFIG} to fill in")
    text = template.replace(SHIPPED_SMACTL, str(smactl)).replace(SHIPPED_CONFIG, str(config))
    lines = [line for line in text.splitlines() if not line.startswith("Documentation=")]
    if _under_home(smactl, config):
        lines = [("# smactl init: the venv or the config lies in a home folder\n"
                  "ProtectHome=read-only") if line == "ProtectHome=yes" else line
                 for line in lines]
    header = f"# Written by `smactl init` for {smactl} with {config}.\n"
    return header + "\n".join(lines) + "\n"


def init_folder(folder: str | pathlib.Path, *, force: bool = False,
                smactl: pathlib.Path | None = None) -> InitResult:
    """Copy the shipped files into `folder` (created if missing) with a writable logs/."""
    dest = pathlib.Path(os.path.abspath(pathlib.Path(folder).expanduser()))
    inside = shipped.inside_package(dest)
    if inside is not None:
        raise InitError(f"{dest}: inside the installed smactl package ({inside}); "
                        "choose a folder of your own")
    exe = smactl if smactl is not None else smactl_executable()
    sources = shipped_files()
    if not force:
        for src in sources:
            if (dest / src.name).exists():
                raise InitError(f"{dest / src.name}: exists (use --force to overwrite)")
    try:
        dest.mkdir(parents=True, exist_ok=True)
        written = []
        for src in sources:
            target = dest / src.name
            if src.name == UNIT_FILE:
                text = unit_text(src.read_text(encoding="utf-8"), exe, dest / UNIT_CONFIG)
                target.write_text(text, encoding="utf-8")
            else:
                shutil.copyfile(src, target)
            written.append(target)
        logs = dest / "logs"
        logs.mkdir(exist_ok=True)
        probe = logs / ".smactl-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise InitError(f"{exc.filename or dest}: cannot write ({exc.strerror or exc})") from None
    return InitResult(dest, tuple(written), logs, exe)


def next_steps(result: InitResult) -> str:
    """What to do after init: the simulated bench, then the lab PC (unit and udev rule)."""
    d = result.folder
    return "\n".join([
        "next:",
        f"  simulated bench:  smactl sim --config {d / 'sim.yaml'}   (one shell)",
        f"                    smactl run --config {d / 'sim.yaml'}   (another; logs in "
        f"{result.logs})",
        f"  commissioning:    smactl commission --sim --config {d / 'sim.yaml'} "
        f"--out {d / 'commission'}",
        f"  lab PC:           edit {d / UNIT_CONFIG} (mcu.port, tracker, log.folder) and put "
        f"your board's serial in {result.rules}, then",
        f"                    sudo cp {result.rules} /etc/udev/rules.d/ && "
        "sudo udevadm control --reload && sudo udevadm trigger",
        "                    sudo useradd --system --groups dialout smactl",
        f"                    sudo cp {result.unit} /etc/systemd/system/ && "
        "sudo systemctl daemon-reload && sudo systemctl enable --now smactl",
    ])
