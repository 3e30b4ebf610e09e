"""``hexview sweep``: evaluate a design grid or random design set (docs/scale.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hexview._commands.common import UserError
from hexview._commands.scale_common import (
    add_execution_options,
    execution_from_args,
    workdir_from_args,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="evaluate a design grid / random design set: limits, workspace, conditioning",
        description="Build every design of SPEC.toml (build_classic_6_6 parameters on a grid "
        "or drawn at random, or a list of geometry files), compute its axis limits, workspace "
        "volume and condition-number distribution, write a Parquet table and print the Pareto "
        "front of the spec's chosen metrics.",
    )
    p.add_argument("spec", type=Path, metavar="SPEC.toml")
    p.add_argument("--out", type=Path, metavar="OUT.parquet",
                   help="the design table (default: SPEC.parquet beside the spec)")
    p.add_argument("--front", type=Path, metavar="FRONT.csv", help="also write the front as CSV")
    add_execution_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hexview.studies import StudyError, run_sweep
    from hexview.studies._engine import write_table
    from hexview.studies.report import print_sweep
    from hexview.studies.sweep import load_sweep_spec

    out = args.out or args.spec.with_suffix(".parquet")
    try:
        cfg = load_sweep_spec(args.spec)
        table, front, cfg = run_sweep(cfg, workdir=workdir_from_args(args, out),
                                      execution=execution_from_args(args))
    except StudyError as exc:
        raise UserError(str(exc)) from None
    write_table(table, out)
    print_sweep(table, front, cfg)
    print(f"{len(table['design'])} designs → {out}")
    if args.front:
        import csv

        cols = [c for c in table if c != "error"]
        with open(args.front, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for i in front:
                w.writerow([table[c][i] for c in cols])
    return 0
