"""`smactl sim --config FILE [--mcu virtual|simavr]`: one process standing in for the bench.

It reads the *daemon's* config (so the pair always agrees) and serves:

- the MCU at `mcu.port` (a symlink to a pty, made where the config says): the Python virtual
  MCU (`sim.devices.virtual_mcu`) or the real firmware in simavr (`sim.devices.simavr_mcu`);
- the HEM plant (`sim.plant.hem`, parameters from `sim.plant.params`, `config/plant.yaml`), or
  an antagonistic pair (`sim.plant.pair`) when `sim.plant` is a pair file
  (`config/plant-pair.yaml`, config/sim-pair.yaml): tendon A on the MCU's channel A, B on B,
  advanced in real time on absolute deadlines every `sim.step_s`, piecewise per applied duty
  change: each duty the MCU applies (with its time stamp) is held until the next, converted to
  the tendon's mean-power voltage `duty_to_volts(duty, mcu.supply_volts)`;
- an OpenIGTLink server on loopback at `tracker.port` (`sim.devices.tracker_server`) publishing the
  base and tip poses of the beam at the plant's angle (constant-curvature geometry with the
  config's axes, the plant's beam length) with `sim.position_noise_m` /
  `sim.orientation_noise_deg` noise, under the config's device names.

Prints ``ready mcu=<path> tracker=<host>:<port>`` once serving (line-buffered), and with
``--csv FILE`` writes the plant's true state (t_s since ready, mono_s = time.monotonic(),
duty, volts, temp_c, angle_deg) every `--csv-period` seconds (for tests and comparison with the
daemon's log; a pair adds duty_b, volts_b, temp_b_c). Fault injection for tests:
``--dropout T0:T1`` (the tracker sends nothing) and
``--unplug T0:T1`` (the USB cable is pulled: the virtual MCU's pty vanishes *and* its output
goes to zero at once, since the Uno is powered by the cable; at T1 a freshly booted, disarmed MCU
appears behind the same link), both in seconds after ready, repeatable. ``--live PORT`` serves
the plant's true state (`/sim/plant`: angle, temperature, duty, volts, unplugged, tracker
dropout) to Foxglove at 50 Hz on 127.0.0.1:PORT (``controller.runtime.live``; the daemon's own
view is at ``live.port``, so give the simulator another). Runs until SIGTERM or SIGINT (exit
0); a bad config exits 2, a device failure 1. The tracker server's client
connects/disconnects are one line each on stderr (``sim: tracker client ... disconnected``).
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, ClassVar, Protocol

from smactl.controller.config.configfile import ConfigError
from smactl.controller.config.daemon_config import LoadedConfig, load_daemon_config
from smactl.drivers.mcu import frame as fr
from smactl.sim.devices.simavr_mcu import SimavrError
from smactl.sim.devices.tracker_server import TrackerServer
from smactl.sim.devices.virtual_mcu import McuConfig, VirtualMcu
from smactl.sim.plant.hem import Plant, duty_to_volts, load_plant_params
from smactl.sim.plant.pair import PairPlant
from smactl.sim.plant.pair_params import is_pair_file, load_pair_params

LOOPBACK = ("127.0.0.1", "localhost", "::1")
LIVE_TOPIC = "/sim/plant"
LIVE_PERIOD_S = 0.02


@dataclass(frozen=True)
class SimPlantRecord:
    """``/sim/plant`` of ``smactl sim --live``: the simulated plant's true state."""

    SCHEMA_NAME: ClassVar[str] = "smactl.SimPlant"
    t_s: float  # since ready
    angle_deg: float
    temp_c: float
    duty: float
    volts: float
    unplugged: bool
    dropout: bool
    duty_b: float = math.nan  # a tendon pair's tendon B (NaN with one tendon)
    volts_b: float = math.nan
    temp_b_c: float = math.nan


class DutySource(Protocol):
    def drain(self) -> list[tuple[float, float, float]]:
        """Duty changes (monotonic time, channel A's duty 0..1, channel B's) since the last
        call, oldest first."""
        ...

    def unplug(self) -> None: ...

    def replug(self) -> None: ...

    def stop(self) -> None: ...


class VirtualSource:
    def __init__(self, link_path: str, board_id: int | None = None) -> None:
        config = McuConfig() if board_id is None else McuConfig(board_id=board_id)
        self.mcu = VirtualMcu(link_path, config)
        self.mcu.start()
        self.path = link_path

    def drain(self) -> list[tuple[float, float, float]]:
        out = []
        with contextlib.suppress(queue.Empty):
            while True:
                ev = self.mcu.duty_queue.get_nowait()
                out.append((ev.t_s, ev.duty, ev.duty_b))
        return out

    def unplug(self) -> None:
        """A pulled USB cable: the port vanishes and, the board being bus-powered, the output
        is off at once (the model reboots now, so its duty-0 event is stamped at the unplug;
        no watchdog delay: there is no power left to run one)."""
        self.mcu.stop()
        self.mcu.reset(fr.ResetCause.PORF)

    def replug(self) -> None:
        """Power back: a fresh boot (disarmed, duty 0) behind a new pty at the same link."""
        self.mcu.reset(fr.ResetCause.PORF)
        self.mcu.start()

    def stop(self) -> None:
        self.mcu.close()


class SimavrSource:
    def __init__(self, link_path: str, board_id: int | None = None) -> None:
        from smactl.sim.devices.simavr_mcu import FIRMWARE_ELF, SimavrMcu

        self.mcu = SimavrMcu(FIRMWARE_ELF, link_path, board_id=board_id).start()
        self._seen = self._seen_b = 0
        self._duties = [0.0, 0.0]

    def drain(self) -> list[tuple[float, float, float]]:
        """Both channels' PWM changes (the harness reports each pin's edges apart), merged in
        time order into (time, A, B) with the other channel's duty held."""
        new_a = self.mcu.history[self._seen:]
        new_b = self.mcu.history_b[self._seen_b:]
        self._seen += len(new_a)
        self._seen_b += len(new_b)
        events = sorted([(e.host_s, 0, e.duty) for e in new_a]
                        + [(e.host_s, 1, e.duty) for e in new_b], key=lambda x: (x[0], x[1]))
        out = []
        for t, ch, duty in events:
            self._duties[ch] = duty
            out.append((t, self._duties[0], self._duties[1]))
        return out

    def unplug(self) -> None:
        raise NotImplementedError("--unplug needs --mcu virtual")

    def replug(self) -> None:
        raise NotImplementedError("--unplug needs --mcu virtual")

    def stop(self) -> None:
        self.mcu.stop()


class BenchSim:
    """Plant + MCU + tracker server; `run(stop)` paces the plant until `stop` is set."""

    def __init__(self, loaded: LoadedConfig, mcu_kind: str | None = None,
                 csv_file: IO[str] | None = None, csv_period_s: float = 0.02,
                 dropouts: tuple[tuple[float, float], ...] = (),
                 unplugs: tuple[tuple[float, float], ...] = (),
                 live_port: int | None = None) -> None:
        cfg = loaded.config
        sc, tc = cfg.sim, cfg.tracker
        if tc.host not in LOOPBACK:
            raise ConfigError(f"{loaded.path}: tracker.host: the simulator serves on loopback "
                              f"only, got {tc.host!r}")
        # a tendon pair when sim.plant is a pair file (config/plant-pair.yaml): two tendons on
        # the MCU's two channels
        self.pair = loaded.plant_path is not None and is_pair_file(loaded.plant_path)
        self.params: Any = (load_pair_params(loaded.plant_path) if self.pair
                            else load_plant_params(loaded.plant_path))
        self.plant: Any = PairPlant(self.params) if self.pair else Plant(self.params)
        self.supply_volts = cfg.mcu.supply_volts
        self.step_s = sc.step_s
        self.mcu_kind = mcu_kind or sc.mcu
        self.link_path = loaded.mcu_port
        Path(self.link_path).parent.mkdir(parents=True, exist_ok=True)
        self.csv_period_s = csv_period_s
        self._csv = csv.writer(csv_file) if csv_file is not None else None
        self._csv_file = csv_file
        geo = tc.geometry
        self.tracker = TrackerServer(
            tc.port, rate_hz=sc.tracker_rate_hz, length_m=self.params.length_m,
            tangent_axis=geo.tangent_axis, normal_axis=geo.normal_axis or (0.0, 0.0, 1.0),
            position_noise_m=sc.position_noise_m, orientation_noise_deg=sc.orientation_noise_deg,
            seed=sc.seed, base_device=tc.base_device, tip_device=tc.tip_device,
            on_event=lambda msg: print(f"sim: {msg}", file=sys.stderr, flush=True), start=True)
        self.tracker.set_angle(self.plant.angle_deg)
        try:
            self.source: DutySource = (
                SimavrSource(self.link_path, sc.board_id) if self.mcu_kind == "simavr"
                else VirtualSource(self.link_path, sc.board_id))
        except Exception:
            self.tracker.stop()
            raise
        self.duty = 0.0
        self.duty_b = 0.0  # a pair's channel B
        self.steps = 0
        self.dropouts = dropouts
        self.unplugs = unplugs
        self.unplugged = False
        self.live: Any = None
        if live_port is not None:
            from smactl.controller.runlog.schema import json_schema
            from smactl.controller.runtime.live import LivePublisher

            try:
                self.live = LivePublisher("127.0.0.1", live_port, name="smactl sim", channels={
                    LIVE_TOPIC: (SimPlantRecord.SCHEMA_NAME, json_schema(SimPlantRecord))})
            except Exception:
                self.source.stop()
                self.tracker.stop()
                raise

    def advance_to(self, t_now: float, t_sim: float) -> float:
        """Integrate the plant from `t_sim` to `t_now`, piecewise per applied duty."""
        for t_ev, duty, duty_b in self.source.drain():
            if t_ev > t_sim:
                seg = min(t_ev, t_now) - t_sim
                if seg > 0:
                    self._step(seg)
                    t_sim += seg
            self.duty, self.duty_b = duty, duty_b
        if t_now > t_sim:
            self._step(t_now - t_sim)
            t_sim = t_now
        self.tracker.set_angle(self.plant.angle_deg)
        self.steps += 1
        return t_sim

    def _step(self, dt_s: float) -> None:
        """The plant over ``dt_s`` at the held duties' voltages (both tendons of a pair)."""
        v = duty_to_volts(self.duty, self.supply_volts)
        if self.pair:
            self.plant.step(v, duty_to_volts(self.duty_b, self.supply_volts), dt_s)
        else:
            self.plant.step(v, dt_s)

    def csv_row(self, t_s: float, mono_s: float) -> list[str]:
        """One ``--csv`` row (a pair appends tendon B's duty, volts and temperature; tendon
        A's are the single tendon's columns)."""
        temps = self.plant.temp_c if self.pair else (self.plant.temp_c,)
        row = [f"{t_s:.4f}", f"{mono_s:.4f}", f"{self.duty:.4f}",
               f"{duty_to_volts(self.duty, self.supply_volts):.4f}", f"{temps[0]:.4f}",
               f"{self.plant.angle_deg:.4f}"]
        if self.pair:
            row += [f"{self.duty_b:.4f}", f"{duty_to_volts(self.duty_b, self.supply_volts):.4f}",
                    f"{temps[1]:.4f}"]
        return row

    def run(self, stop: threading.Event, on_ready: Callable[[], None] | None = None) -> None:
        if on_ready is not None:
            on_ready()
        t0 = t_sim = time.monotonic()
        nxt = t0
        next_csv = next_live = t0
        self.tracker.dropout_at = lambda _t: (
            ("base", "tip") if any(a <= time.monotonic() - t0 < b for a, b in self.dropouts)
            else ())
        while not stop.is_set():
            rel = time.monotonic() - t0
            pulled = any(a <= rel < b for a, b in self.unplugs)
            if pulled != self.unplugged:
                self.unplugged = pulled
                (self.source.unplug if pulled else self.source.replug)()
                print(f"{'unplugged' if pulled else 'replugged'} t_s={rel:.3f}", flush=True)
            nxt += self.step_s
            delay = nxt - time.monotonic()
            if delay > 0:
                stop.wait(delay)
            now = time.monotonic()
            if now - nxt > 0.1:  # far behind (machine stalled): skip ahead, keep integrating
                nxt = now
            t_sim = self.advance_to(now, t_sim)
            if self._csv is not None and now >= next_csv:
                next_csv += self.csv_period_s
                self._csv.writerow(self.csv_row(now - t0, now))
            if self.live is not None and now >= next_live:
                next_live += LIVE_PERIOD_S
                self.publish_live(now - t0, any(a <= now - t0 < b for a, b in self.dropouts))

    def publish_live(self, t_s: float, dropout: bool) -> None:
        """The plant's true state to the live view (nothing without a subscriber)."""
        if self.live is None or not self.live.subscribed:
            return
        from smactl.controller.runlog.records import to_payload

        temps = self.plant.temp_c if self.pair else (self.plant.temp_c, math.nan)
        rec = SimPlantRecord(t_s, self.plant.angle_deg, temps[0], self.duty,
                             duty_to_volts(self.duty, self.supply_volts), self.unplugged,
                             dropout,
                             self.duty_b if self.pair else math.nan,
                             duty_to_volts(self.duty_b, self.supply_volts) if self.pair
                             else math.nan, temps[1])
        self.live.publish(LIVE_TOPIC, to_payload(rec), wall_ns=time.time_ns())

    def close(self) -> None:
        if self.live is not None:
            self.live.close()
        self.source.stop()
        self.tracker.stop()
        if self._csv_file is not None:
            self._csv_file.flush()


def run_sim(config_path: str | os.PathLike[str], mcu_kind: str | None = None,
            csv_path: str | None = None, csv_period_s: float = 0.02,
            stop: threading.Event | None = None,
            dropouts: tuple[tuple[float, float], ...] = (),
            unplugs: tuple[tuple[float, float], ...] = (),
            live_port: int | None = None) -> int:
    loaded = load_daemon_config(config_path, check_files=False)
    stop = stop if stop is not None else threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
    with contextlib.ExitStack() as stack:
        csv_file = None
        if csv_path:
            csv_file = stack.enter_context(open(csv_path, "w", newline="", buffering=1))
        try:
            sim = BenchSim(loaded, mcu_kind, csv_file, csv_period_s, dropouts, unplugs,
                           live_port)
        except ConfigError:
            raise
        except OSError as exc:  # a port in use, a pty or a folder it cannot make: exit 2
            why = exc.strerror if exc.strerror and exc.filename is None else exc
            print(f"smactl sim: cannot start: {why}", file=sys.stderr)
            return 2
        except SimavrError as exc:  # no harness or firmware to run: the user's to fix
            print(f"smactl sim: cannot start: {exc}", file=sys.stderr)
            return 2
        except Exception as exc:
            print(f"smactl sim: cannot start: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 1
        stack.callback(sim.close)
        if csv_file is not None:  # the header once the plant file has said what it is
            csv_file.write("t_s,mono_s,duty,volts,temp_c,angle_deg"
                           + (",duty_b,volts_b,temp_b_c\n" if sim.pair else "\n"))
        tc = loaded.config.tracker

        def ready() -> None:
            live = f" live=ws://127.0.0.1:{sim.live.port}" if sim.live is not None else ""
            print(f"ready mcu={sim.link_path} tracker={tc.host}:{tc.port} mcu_kind={sim.mcu_kind}"
                  f"{live}", flush=True)

        sim.run(stop, ready)
    print("stopped", flush=True)
    return 0
