"""Python wrapper around the simavr harness that runs the real firmware ELF (`sim/simavr/`).

The harness `sim/simavr/build/smactl-simavr [--board-id ID] ELF LINK_PATH` connects the
simulated ATmega328P's UART0 to a pty behind LINK_PATH, paces the simulation to the wall clock,
and prints, line buffered: ``ready pty=<slave> link=<LINK_PATH>`` once,
``pwm t_us=<sim µs> duty=<0..10000> drive=<float|low|high|pwm>`` at every change of the applied
duty or of how the pin is driven (float: PB1 is an input, only the gate pull-down holds the
MOSFET off), ``driven t_us=<µs> cycles=<n> level=<low|high>`` when PB1 first becomes an output
after power-up or a reset, the same for channel B (protocol v4: OC1B, Uno pin 10, PB2) as
``pwm_b ...`` and ``driven_b ...``, and ``reset t_us=<µs>`` on an MCU reset. `--board-id`
preloads the EEPROM's board id (two instances with different ids are two boards).
SIGTERM/SIGINT: exit 0; errors: exit 2 with a message on stderr.

`SimavrMcu(elf, link_path, board_id=...).start()` runs it and keeps the duty history (simulated
and host times) so tests, benchmarks and a plant can follow the PWM output.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

REPO = pathlib.Path(__file__).resolve().parent.parent.parent
HARNESS = REPO / "sim" / "simavr" / "build" / "smactl-simavr"
FIRMWARE_ELF = REPO / "firmware" / "build" / "smactl_fw.elf"
FIRMWARE_TEST_ELF = REPO / "firmware" / "build" / "smactl_fw_test.elf"
DUTY_FULL = 10000
SETUP_S = 0.03  # start() returns this long after the firmware's first instructions


class SimavrError(RuntimeError):
    """The harness could not be built, started, or it failed."""


@dataclass(frozen=True)
class PwmEvent:
    t_us: int  # simulated time
    duty_raw: int  # 0..10000 (0 while the pin floats)
    host_s: float  # time.monotonic() when the line was read
    drive: str = "low"  # float (an input), low, high or pwm

    @property
    def duty(self) -> float:
        return self.duty_raw / DUTY_FULL

    @property
    def duty_b_raw(self) -> int:
        with self._cond:
            return self.history_b[-1].duty_raw if self.history_b else 0

    @property
    def duty_b(self) -> float:
        """Channel B's applied duty (v4), 0..1."""
        return self.duty_b_raw / DUTY_FULL

    @property
    def floating(self) -> bool:
        return self.drive == "float"


@dataclass(frozen=True)
class DrivenEvent:
    """PB1 became an output `cycles` CPU cycles after power-up or a reset, at `level`."""

    t_us: int
    cycles: int
    level: str
    host_s: float


@dataclass(frozen=True)
class ResetEvent:
    t_us: int
    host_s: float


def toolchain_problem() -> str | None:
    """Why the firmware or the harness cannot be built here, or None if they can."""
    for tool in ("avr-gcc", "avr-objcopy", "make", "gcc", "pkg-config"):
        if shutil.which(tool) is None:
            return f"{tool} not found (apt-get install gcc-avr avr-libc libsimavr-dev " \
                   f"libelf-dev pkg-config)"
    probe = subprocess.run(
        ["pkg-config", "--exists", "simavr", "simavrparts"], capture_output=True, check=False
    )
    if probe.returncode != 0:
        return "pkg-config cannot find simavr (apt-get install libsimavr-dev libelf-dev)"
    return None


def build_all(repo: pathlib.Path = REPO, timeout_s: float = 300.0) -> None:
    """`make -C firmware`, `make -C firmware test-build`, `make -C sim/simavr`.

    Needs a source checkout (the firmware and harness sources are not installed with smactl).
    """
    for sub in ("firmware/Makefile", "sim/simavr/Makefile"):
        if not (repo / sub).is_file():
            raise SimavrError(
                f"{repo / sub} not found: building the firmware and the simavr harness needs the"
                " smactl source checkout (an installed smactl does not carry the sources)"
            )
    for args in (["-C", "firmware"], ["-C", "firmware", "test-build"], ["-C", "sim/simavr"]):
        out = subprocess.run(
            ["make", *args], cwd=repo, capture_output=True, text=True, timeout=timeout_s,
            check=False,
        )
        if out.returncode != 0:
            raise SimavrError(f"make {' '.join(args)} failed:\n{out.stdout}\n{out.stderr}")


class SimavrMcu:
    def __init__(
        self, elf: str | os.PathLike[str], link_path: str | os.PathLike[str],
        harness: str | os.PathLike[str] = HARNESS, env: dict[str, str] | None = None,
        board_id: int | None = None,
    ) -> None:
        if board_id is not None and not 0 <= board_id <= 0xFFFFFFFF:
            raise SimavrError(f"board_id {board_id:#x} does not fit u32")
        self.board_id = board_id
        self.elf = str(elf)
        self.link_path = str(link_path)
        self.harness = str(harness)
        self.env = env
        self.pty_path: str | None = None
        self.history: list[PwmEvent] = []  # channel A (OC1A, pin 9)
        self.history_b: list[PwmEvent] = []  # channel B (OC1B, pin 10; v4)
        self.resets: list[ResetEvent] = []
        self.driven: list[DrivenEvent] = []
        self.driven_b: list[DrivenEvent] = []
        self.other_lines: list[str] = []
        self._stderr: list[str] = []
        self._proc: subprocess.Popen[str] | None = None
        self._cond = threading.Condition()
        self._ready = False
        self._threads: list[threading.Thread] = []

    # -- lifecycle -------------------------------------------------------------------------

    def start(self, timeout_s: float = 10.0) -> SimavrMcu:
        if self.is_running:
            raise SimavrError("harness already running")
        for path, what in ((self.harness, "harness (make -C sim/simavr)"),
                           (self.elf, "firmware ELF (make -C firmware)")):
            if not os.path.exists(path):
                where = ("" if (REPO / "sim/simavr/Makefile").is_file() else
                         "; it is built in the smactl source checkout (an installed smactl"
                         " does not carry the firmware and harness sources)")
                raise SimavrError(f"{what} not found: {path}{where}")
        self._ready = False
        self.pty_path = None
        env = dict(os.environ, **self.env) if self.env else None
        id_args = [] if self.board_id is None else ["--board-id", f"{self.board_id:#x}"]
        self._proc = subprocess.Popen(
            [self.harness, *id_args, self.elf, self.link_path], stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, bufsize=1, env=env,
        )
        self._threads = [
            threading.Thread(target=self._read_stdout, args=(self._proc,), daemon=True),
            threading.Thread(target=self._read_stderr, args=(self._proc,), daemon=True),
        ]
        for t in self._threads:
            t.start()
        with self._cond:
            # Ready means the pty is up *and* the initial duty line (printed right after
            # "ready") has been read, so history[0] is the boot state.
            ok = self._cond.wait_for(
                lambda: (self._ready and bool(self.history))
                or (self._proc is not None and self._proc.poll() is not None),
                timeout=timeout_s,
            )
        if not self._ready:
            self.kill()
            why = "exited" if ok else f"not ready within {timeout_s:g} s"
            raise SimavrError(f"smactl-simavr {why}: {self.stderr.strip()[-2000:]}")
        # "ready" comes before the first instruction: bytes written before setup() has enabled
        # the UART are lost (as in a bootloader). Wait for the firmware's first instructions
        # (PB1 driven) and then SETUP_S, far more than setup() takes.
        with self._cond:
            self._cond.wait_for(
                lambda: bool(self.driven) or (self._proc is not None
                                              and self._proc.poll() is not None),
                timeout=timeout_s,
            )
        time.sleep(SETUP_S)
        return self

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM and wait: the harness removes its link and exits 0."""
        proc = self._proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=timeout_s)
        self._join()
        return proc.returncode

    def kill(self) -> None:
        """SIGKILL (a crash): the pty vanishes and the stale link is left behind, as it would
        be; remove it yourself or let the next start() replace it."""
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)
        self._join()

    def _join(self) -> None:
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads = []

    def restart(self, timeout_s: float = 10.0) -> SimavrMcu:
        self.stop()
        return self.start(timeout_s)

    def __enter__(self) -> SimavrMcu:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def is_running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def returncode(self) -> int | None:
        return self._proc.returncode if self._proc is not None else None

    @property
    def stderr(self) -> str:
        with self._cond:
            return "".join(self._stderr)

    # -- observation -----------------------------------------------------------------------

    @property
    def duty_raw(self) -> int:
        with self._cond:
            return self.history[-1].duty_raw if self.history else 0

    @property
    def duty(self) -> float:
        return self.duty_raw / DUTY_FULL

    @property
    def duty_b_raw(self) -> int:
        with self._cond:
            return self.history_b[-1].duty_raw if self.history_b else 0

    @property
    def duty_b(self) -> float:
        """Channel B's applied duty (v4), 0..1."""
        return self.duty_b_raw / DUTY_FULL

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until `predicate()` (evaluated under the event lock) holds, or time out."""
        with self._cond:
            return self._cond.wait_for(predicate, timeout=timeout_s)

    def wait_duty(self, predicate: Callable[[int], bool], timeout_s: float) -> bool:
        return self.wait_for(
            lambda: bool(self.history) and predicate(self.history[-1].duty_raw), timeout_s
        )

    def events_since(self, host_s: float) -> list[PwmEvent]:
        with self._cond:
            return [e for e in self.history if e.host_s >= host_s]

    # -- reader threads --------------------------------------------------------------------

    def _read_stdout(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            now = time.monotonic()
            words = line.split()
            fields = dict(w.split("=", 1) for w in words[1:] if "=" in w)
            with self._cond:
                with contextlib.suppress(KeyError, ValueError):
                    if words and words[0] == "ready":
                        self.pty_path = fields.get("pty")
                        self._ready = True
                    elif words and words[0] in ("pwm", "pwm_b"):
                        (self.history if words[0] == "pwm" else self.history_b).append(PwmEvent(
                            int(fields["t_us"]), int(fields["duty"]), now,
                            fields.get("drive", "low"),
                        ))
                    elif words and words[0] in ("driven", "driven_b"):
                        (self.driven if words[0] == "driven" else self.driven_b).append(
                            DrivenEvent(int(fields["t_us"]), int(fields["cycles"]),
                                        fields["level"], now))
                    elif words and words[0] == "reset":
                        self.resets.append(ResetEvent(int(fields["t_us"]), now))
                    else:
                        self.other_lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def _read_stderr(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            with self._cond:
                self._stderr.append(line)
                if len(self._stderr) > 1000:
                    del self._stderr[:500]
