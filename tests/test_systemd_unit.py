"""config/smactl.service: sandboxed (systemd-analyze security), valid (verify), restart policy.

The systemd checks need `systemd-analyze` (Debian package systemd; it works on unit files
without systemd running as PID 1) and skip, saying so, where it is missing.
"""

from __future__ import annotations

import pathlib
import re
import shutil
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
UNIT = REPO / "config" / "smactl.service"
MAX_EXPOSURE = 3.0
ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed "
                                   "(Debian package systemd; scripts/bootstrap installs it)")


def directives() -> dict[str, list[str]]:
    """Key -> values (in order) over all sections; comments and blank lines skipped."""
    out: dict[str, list[str]] = {}
    for line in UNIT.read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if not line or line.startswith(("#", ";", "[")):
            continue
        key, _, value = line.partition("=")
        out.setdefault(key.strip(), []).append(value.strip())
    return out


def test_restart_policy_and_device_dependency() -> None:
    d = directives()
    assert d["RestartPreventExitStatus"] == ["2"]  # a bad config (exit 2) is not restarted
    assert d["Restart"] == ["on-failure"]
    assert "BindsTo" not in d  # a USB re-enumeration must not stop the service
    device = r"dev-smactl\x2dmcu.device"
    assert any(device in v.split() for v in d["Wants"])
    assert any(device in v.split() for v in d["After"])
    assert d["CPUSchedulingPolicy"] == ["fifo"]
    assert {"char-ttyACM rw", "char-ttyUSB rw"} <= set(d["DeviceAllow"])
    assert d["StateDirectory"] == ["smactl"]


def test_daemon_exit_code_for_a_bad_config_is_the_one_the_unit_does_not_restart() -> None:
    from smactl.controller.runtime.daemon import EXIT_CONFIG

    assert str(EXIT_CONFIG) in directives()["RestartPreventExitStatus"]


@needs_analyze
def test_security_exposure_at_most_3() -> None:
    proc = subprocess.run([ANALYZE, "security", "--offline=yes", "--no-pager", str(UNIT)],
                          capture_output=True, text=True, timeout=60)
    found = re.search(r"Overall exposure level for smactl\.service: (\d+\.\d+)", proc.stdout)
    assert found, proc.stdout + proc.stderr
    exposure = float(found.group(1))
    assert exposure <= MAX_EXPOSURE, proc.stdout
    # --threshold counts in tenths in systemd 252: the tool's own verdict must agree.
    proc = subprocess.run([ANALYZE, "security", "--offline=yes", "--no-pager",
                           f"--threshold={int(MAX_EXPOSURE * 10)}", str(UNIT)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout[-3000:]


@needs_analyze
def test_verify_clean(tmp_path: pathlib.Path) -> None:
    """`verify` checks that ExecStart= exists: point it at this checkout's smactl instead of
    /opt/smactl, the rest of the unit unchanged."""
    smactl = REPO / ".venv" / "bin" / "smactl"
    if not smactl.exists():
        pytest.skip(f"{smactl} not installed (run scripts/bootstrap)")
    text = UNIT.read_text(encoding="utf-8")
    assert "/opt/smactl/.venv/bin/smactl " in text
    unit = tmp_path / "smactl.service"
    unit.write_text(text.replace("/opt/smactl/.venv/bin/smactl", str(smactl)), encoding="utf-8")
    proc = subprocess.run([ANALYZE, "verify", str(unit)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "" and proc.stderr.strip() == "", (
        proc.stdout + proc.stderr)


RULES = REPO / "config" / "99-smactl.rules"
USB_IDS = {("2341", "0043"), ("2341", "0001"), ("0403", "6001"), ("1a86", "7523")}


def test_udev_rule_names_each_board_kind_and_pins_one_board() -> None:
    """The Uno (16U2 and 8U2), FTDI clones and CH340 clones; each naming rule also matches
    something only one board has (its serial number, or for the serial-less CH340 its port)."""
    found = set()
    for line in RULES.read_text(encoding="utf-8").splitlines():
        if line.startswith("#") or 'SYMLINK+="smactl-mcu"' not in line:
            continue
        vid = re.search(r'ATTRS\{idVendor\}=="([0-9a-f]{4})"', line)
        pid = re.search(r'ATTRS\{idProduct\}=="([0-9a-f]{4})"', line)
        assert vid and pid, line
        found.add((vid.group(1), pid.group(1)))
        assert 'ATTRS{serial}=="' in line or 'KERNELS=="' in line, line
        assert 'TAG+="systemd"' in line  # the unit's dev-smactl\x2dmcu.device
    assert found == USB_IDS


def _init_unit(tmp_path: pathlib.Path, folder: pathlib.Path) -> pathlib.Path:
    from smactl.controller.workflows.init import init_folder

    smactl = pathlib.Path(sys.executable).parent / "smactl"
    if not smactl.is_file():
        pytest.skip(f"{smactl} not installed")
    return init_folder(folder, smactl=smactl).unit


def test_init_fills_in_this_installation(tmp_path: pathlib.Path) -> None:
    unit = _init_unit(tmp_path, tmp_path / "etc")
    text = unit.read_text(encoding="utf-8")
    smactl = pathlib.Path(sys.executable).parent / "smactl"
    assert f"ExecStart={smactl} run --config {tmp_path / 'etc' / 'hardware.yaml'}" in text
    settings = [line for line in text.splitlines() if not line.startswith("#")]
    assert not [line for line in settings if "/opt/smactl" in line or "/etc/smactl" in line]
    assert "ProtectHome=yes" in text  # /tmp is not a home


def test_init_unit_for_a_home_folder_reads_it() -> None:
    from smactl.controller.workflows.init import unit_text

    text = unit_text(UNIT.read_text(encoding="utf-8"), pathlib.Path("/home/lab/v/bin/smactl"),
                     pathlib.Path("/home/lab/smactl/hardware.yaml"))
    assert "\nProtectHome=read-only\n" in text and "ProtectHome=yes" not in text


@needs_analyze
def test_init_unit_verifies_and_stays_sandboxed(tmp_path: pathlib.Path) -> None:
    unit = _init_unit(tmp_path, tmp_path / "etc")
    proc = subprocess.run([ANALYZE, "verify", str(unit)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and proc.stderr.strip() == "", proc.stdout + proc.stderr
    proc = subprocess.run([ANALYZE, "security", "--offline=yes", "--no-pager",
                           f"--threshold={int(MAX_EXPOSURE * 10)}", str(unit)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout[-3000:]
