"""``smactl train``: fit the HRNN and write a model file the config can point to.

``smactl train --sim`` records the Figure-6-style excitations from the simulated plant and
trains on them; the model shipped in ``config/hrnn-default.json`` was made this way
(``smactl train --sim --method nnls -o config/hrnn-default.json``). Training from logged
excitation runs (``smactl train LOG…``) reads the ``/angle`` and ``/temperature`` channels
of MCAP logs written by ``smactl identify excite``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from typing import Any

from controller.core import hrnn
from controller.core.hrnn import DEFAULT_CHI
from controller.ident.hrnn_train import Dataset, FitReport, fit, normalisation_for


def train(
    train_data: Dataset,
    test_data: Dataset,
    method: str = "nnls",
    chi: float = DEFAULT_CHI,
    max_epochs: int = 65,
    sample_period_s: float = 0.02,
    source: str = "",
) -> tuple[hrnn.HrnnModel, FitReport]:
    model0 = hrnn.initial_model(normalisation_for(train_data), chi=chi)
    model, report = fit(model0, train_data, test_data, method, max_epochs)  # type: ignore[arg-type]
    return model.with_weights(
        model.weights_sq,
        sample_period_s=sample_period_s,
        source=source,
        train_samples=int(train_data.temp_c.size),
        test_samples=int(test_data.temp_c.size),
    ), report


def format_report(r: FitReport) -> str:
    return (
        f"{r.method}: {r.n_neurons} neurons, {r.epochs} epochs, {r.seconds:.1f} s\n"
        f"  cost (19)  train {r.train_cost_initial:.4g} -> {r.train_cost:.4g}"
        f"   test {r.test_cost_initial:.4g} -> {r.test_cost:.4g}\n"
        f"  RMS error  train {r.train_rms_deg:.3f}°   test {r.test_rms_deg:.3f}°\n"
        f"  constraint (18)  Σw² = {r.constraint_sum:.4f}"
    )


def add_cli(subparsers: Any) -> None:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "train", help="train the HRNN (from the simulated plant, or from logged excitation runs)"
    )
    p.add_argument("logs", nargs="*", type=pathlib.Path, help="MCAP logs of excitation runs")
    p.add_argument("--sim", action="store_true", help="record the excitations from the plant")
    p.add_argument("--method", choices=("nnls", "lm"), default="nnls")
    p.add_argument("--chi", type=float, default=DEFAULT_CHI)
    p.add_argument("--epochs", type=int, default=65, help="LM epochs (paper: 65)")
    p.add_argument("--dt", type=float, default=0.02, help="sample period of the data, s")
    p.add_argument("-o", "--output", type=pathlib.Path, required=True, help="model file to write")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    if args.sim == bool(args.logs):
        print("smactl train: give either --sim or one or more MCAP logs", file=sys.stderr)
        return 2
    if args.sim:
        from sim.plant.hrnn_data import plant_datasets

        train_data, test_data = plant_datasets(dt_s=args.dt)
        source = f"simulated plant (config/plant.yaml), dt {args.dt} s"
    else:
        from controller.runlog.datasets import datasets_from_logs, describe_sources

        try:
            train_data, test_data = datasets_from_logs(args.logs)
            for line in describe_sources(args.logs):
                print(line, file=sys.stderr)
        except ValueError as exc:
            print(f"smactl train: {exc}", file=sys.stderr)
            return 2
        source = ", ".join(str(p) for p in args.logs)
    print(
        f"training on {train_data.temp_c.size} samples, testing on {test_data.temp_c.size}",
        file=sys.stderr,
    )
    model, report = train(
        train_data, test_data, args.method, args.chi, args.epochs, args.dt, source
    )
    print(format_report(report))
    hrnn.save(model, args.output)
    print(f"wrote {args.output}")
    return 0
