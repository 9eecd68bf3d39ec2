"""``workbench db build|info|plan|ingest``: the expert database of simulated drapes (docs/fitting.md)."""

from __future__ import annotations

import sys

from scanner_io.errors import InputError

def _plan_args(p):
    p.add_argument("--sets", type=int, default=366, help="parameter sets in the plan (default 366, x3 seeds = 1098)")
    p.add_argument("--seeds-per-set", type=int, default=3, help="seeds (re-drapes) per parameter set (default 3)")
    p.add_argument("--softening-fraction", type=float, default=0.25,
                   help="fraction of sets with nonlinear (softening) bending (default 0.25)")
    p.add_argument("--spacing", type=float, default=None, metavar="M", help="simulation grid spacing (default 0.006)")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--seed", type=int, default=0, help="seed of the Sobol design and the drape perturbations")


def add_parser(sub):
    p = sub.add_parser("db", help="build or inspect the expert database of simulated drapes",
                       description="The expert database (SQLite): simulated drapes over the parameters of real "
                                   "fabrics, used as the starting point of 'workbench fit'.")
    dsub = p.add_subparsers(dest="db_command", metavar="ACTION")
    dsub.required = True
    b = dsub.add_parser("build", help="plan, simulate (Dask tasks) and measure a database")
    b.add_argument("--out", required=True, help="database file to write (.sqlite)")
    b.add_argument("--plan", help="use this plan JSON (from 'workbench db plan') instead of making one")
    _plan_args(b)
    b.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler address (default: a LocalCluster)")
    b.add_argument("--workers", type=int, default=1, help="LocalCluster worker processes (default 1)")
    b.add_argument("--batch-size", type=int, default=8, help="drapes per task / Warp launch (default 8)")
    b.add_argument("--device", default="cpu", help="Warp device of the workers: cpu or cuda")
    b.add_argument("--append", action="store_true", help="add to an existing database")
    b.add_argument("--json", metavar="OUT", help="write the build summary JSON here ('-' = stdout)")
    i = dsub.add_parser("info", help="summarise a database")
    i.add_argument("database", nargs="?", help="database file (default: the shipped assets/expert_db.sqlite)")
    i.add_argument("--json", metavar="OUT", default="-", help="write the summary JSON here (default stdout)")
    i.add_argument("--seed", type=int, default=0, help="random seed (a summary is deterministic; kept for the "
                                                         "contract: every command takes --seed, DESIGN §3)")
    pl = dsub.add_parser("plan", help="write a database plan JSON (for a GPU box: python -m sim.fitting.gpu_batch)")
    pl.add_argument("--out", required=True, help="plan JSON to write")
    _plan_args(pl)
    pl.add_argument("--json", metavar="OUT", help="write a summary JSON here")
    g = dsub.add_parser("ingest", help="measure gpu_batch npz files and write them into a database")
    g.add_argument("plan", help="the plan JSON the npz files were simulated from")
    g.add_argument("npz", nargs="+", help="npz files written by python -m sim.fitting.gpu_batch")
    g.add_argument("--out", required=True, help="database file to write")
    g.add_argument("--append", action="store_true", help="add to an existing database")
    g.add_argument("--json", metavar="OUT", help="write the summary JSON here")
    g.add_argument("--seed", type=int, default=0, help="random seed (measuring is deterministic; kept for the "
                                                         "contract)")
    return p


def _make_plan(args) -> dict:
    from sim.fitting.plan import make_plan

    return make_plan(args.sets, args.seeds_per_set, seed=args.seed, softening_fraction=args.softening_fraction,
                     spacing_m=args.spacing, max_steps=args.max_steps)


def run(args):
    import contextlib

    # Warp logs to stdout, where '--json -' writes the result: send the logs to stderr
    with contextlib.redirect_stdout(sys.stderr):
        return _run(args)


def _run(args):
    from sim.fitting.plan import read_plan, write_plan
    from workbench.cli import check_output_file

    if args.db_command in ("plan", "build", "ingest"):
        # an output, not an input: a read-only folder is said as such, before the plan or the simulations
        check_output_file(args.out, "--out")
    if args.db_command == "plan":
        plan = _make_plan(args)
        write_plan(plan, args.out)
        return {"plan": args.out, "tasks": len(plan["tasks"]), "spacing_m": plan["spacing_m"]}
    if args.db_command == "build":
        from sim.fitting.build import build_database

        plan = read_plan(args.plan) if args.plan else _make_plan(args)
        return build_database(plan, args.out, scheduler=args.scheduler, workers=args.workers,
                              batch_size=args.batch_size, device=args.device, append=args.append)
    if args.db_command == "ingest":
        from sim.fitting.build import ingest_npz

        return ingest_npz(args.npz, read_plan(args.plan), args.out, append=args.append)
    if args.db_command == "info":
        from sim.fitting.expert_db import DEFAULT_DATABASE, database_summary

        return database_summary(args.database or DEFAULT_DATABASE)
    raise InputError(f"unknown db action {args.db_command}")
