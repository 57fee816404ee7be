"""The ``nodtamp`` command line: solve, eval, report, demo, train-ndf, bench, record-demo, add-demo,
emit-domain, record-demos.

Each command imports what it runs when it runs, so ``nodtamp --help`` stays fast; the method names come
from :data:`nodtamp.methods.METHODS`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nodtamp.cli_demos import CATEGORIES, add_demo_commands
from nodtamp.errors import NodTampError
from nodtamp.methods import METHODS, get_method

BENCHES = ("ndf", "ndf-designs", "planning", "sim", "skills", "toolhang")
GRASP_HELP = "how the simulator holds grasps: finger friction + a bounded constraint aid, or friction alone"
METHOD_HELP = ("pipeline configuration: " + ", ".join(METHODS) + " (nodtamp.methods.METHODS); or a method "
               "without corrections plus some of them, e.g. ours-paper+next_minimum")


def _method_name(name: str) -> str:
    """``--method``: a method name (``nodtamp.methods.get_method`` takes it), else argparse's error."""
    try:
        return get_method(name).name
    except NodTampError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _cmd_train_ndf(args: argparse.Namespace) -> int:
    from nodtamp.ndf.training_run import train_ndf

    train_ndf(args.category, args.steps, seed=args.seed, run_dir=args.run_dir, threads=args.threads,
              frame=args.frame, export=not args.no_export, design=args.design, device=args.device,
              out_dir=args.out_dir, init_from=args.init_from, consistency=args.consistency, lr=args.lr,
              lr_final=args.lr_final, tabletop_views=args.tabletop_views, partial_fraction=args.partial_fraction,
              frame_fit=args.frame_fit, train_instances=args.instances)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "ndf":
        from nodtamp.bench.ndf import run_ndf_benchmark

        run_ndf_benchmark(json_path=args.json, seed=args.seed, quick=args.quick)
    elif args.what == "ndf-designs":
        from nodtamp.bench.ndf_designs import parse_design_args, run_design_comparison

        designs = parse_design_args(args.weights or [])
        run_design_comparison(designs, json_path=args.json, seed=args.seed, quick=args.quick)
    elif args.what == "skills":
        from nodtamp.bench.skills import run_skills_benchmark

        run_skills_benchmark(json_path=args.json)
    elif args.what == "planning":
        from nodtamp.bench.planning import run_planning_benchmark

        run_planning_benchmark(
            args.problem or "TableClearHard", seeds=1 if args.quick else args.planning_seeds, threads=args.threads,
            json_path=args.json,
        )
    elif args.what == "sim":
        from nodtamp.bench.sim import run_sim_benchmark

        run_sim_benchmark(json_path=args.json, seeds=3 if args.quick else args.seeds)
    elif args.what == "toolhang":
        from nodtamp.bench.toolhang import run_toolhang_benchmark

        run_toolhang_benchmark(seeds=1 if args.quick else args.toolhang_seeds, json_path=args.json)
    return 0


def _cmd_solve(args: argparse.Namespace) -> int:
    from nodtamp.plan import Status
    from nodtamp.solve import SolveSettings, solve
    from nodtamp.tasks import make_backend

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    settings = SolveSettings(planner=args.planner, noise_sigma_m=args.noise_cm / 100.0)
    def backend_factory(problem, seed):
        return make_backend(problem, seed, grasp_mode=args.grasp)

    sol = solve(args.problem, seed=args.seed, method=args.method, settings=settings, backend_factory=backend_factory)
    print(f"status: {sol.status.value}")
    for m in sol.messages:
        print(f"  {m}")
    print("skeleton: " + ", ".join(sol.skeleton))
    print("chosen demos: " + ", ".join(sol.chosen_demos))
    print("timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in sol.timings.items()))
    outcome = None
    try:
        if sol.status is Status.SOLVED and not args.no_execute:
            outcome = sol.execute(gif=args.gif, replan=args.replan)
            print(f"executed: success={outcome.success} {'; '.join(outcome.messages)}")
            if args.gif:
                print(f"wrote {args.gif}")
    finally:
        sol.close()
    if args.json:
        d = sol.to_dict(outcome)
        d.setdefault("success", False)
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(d, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0 if outcome is not None and outcome.success else 1


def _cmd_eval(args: argparse.Namespace) -> int:
    from nodtamp.evaluate import run_trials

    out = args.out or f"results/{args.task}_{args.method}.jsonl"
    rows = run_trials(
        args.task, args.method, args.trials, out, seed=args.seed, split=args.split, workers=args.workers,
        noise_cm=args.noise_cm, ray=args.ray, replan=args.replan, grasp_mode=args.grasp,
        ndf_weights=args.ndf_weights, layouts=args.layouts,
    )
    ok = sum(r["success"] for r in rows)
    print(f"{args.task} {args.method}: {ok}/{len(rows)} successful ({args.split} seeds) -> {out}")
    return 0


def _cmd_campaign(args: argparse.Namespace) -> int:
    from nodtamp.campaign import cell_status, run_campaign

    if args.list:
        for c in cell_status(args.out):
            print(f"{c['trials']:3d} trials, {c['successes']:3d} successes  {c['file']}")
        return 0
    res = run_campaign(args.out, trials=args.trials, workers=args.workers, only=args.only,
                       allow_dirty=args.allow_dirty)
    for c in res["cells"]:
        print(f"{c['successes']}/{c['trials']}  {c['file']}")
    print(f"commit {res['commit']}: wrote {args.out}/REPORT.md and {args.out}/report.json")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from nodtamp.report import build_report

    cmd = "nodtamp report " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else ""
    figs = build_report(args.results, args.out, args.json, command=cmd, readme=args.readme)
    print(json.dumps(figs["success"], indent=1))
    print(f"wrote {args.out}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from nodtamp.bench.showcase import run_demo

    run_demo(Path(args.out))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="nodtamp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train-ndf", help="train a neural descriptor field for one object category (CPU)")
    p.add_argument("--category", required=True, choices=CATEGORIES)
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--run-dir", default=None, help="checkpoints/logs (default runs/ndf-CATEGORY); resumes")
    p.add_argument("--threads", type=int, default=0,
                   help="torch CPU threads (default: torch's choice); 1 avoids stalls when cores are shared")
    p.add_argument("--no-export", action="store_true", help="do not overwrite the shipped weights")
    p.add_argument("--frame", default="latent", choices=("latent", "pca"),
                   help="the decoder's equivariant frame (nodtamp.ndf.model.NDFConfig.frame)")
    p.add_argument("--frame-fit", default=None, choices=("none", "spin"),
                   help="settle the latent frame on each cloud by the field's reconstruction (NDFConfig.frame_fit; "
                        "inference only); default: none, or the --init-from file's")
    # nodtamp.ndf.training_run.DESIGNS, spelled out: importing nodtamp.ndf loads torch (tests keep them equal).
    p.add_argument("--design", default="global", choices=("global", "local", "local-free"),
                   help="global: one latent per cloud; local: per-point features read at each query "
                        "(nodtamp.ndf.local_features) in the decoder frame; local-free: without a global frame")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"),
                   help="where to train; the weights load and run on the CPU either way")
    p.add_argument("--out-dir", default=None, help="write the weights here (default: the shipped weights folder)")
    p.add_argument("--init-from", metavar="FILE", help="fine-tune: start from these weights (<category>.pt)")
    p.add_argument("--consistency", type=float, default=0.0, metavar="W", help="weight of the descriptor-"
                   "consistency term between two views of one shape (default 0, as the shipped weights)")
    p.add_argument("--lr", type=float, help="initial step size (default 1e-3)")
    p.add_argument("--lr-final", type=float, help="final step size of the cosine decay (default 1e-4)")
    p.add_argument("--tabletop-views", type=float, default=0.0, metavar="F",
                   help="fraction of partial views seen as by the tabletop cameras, from above (default 0)")
    p.add_argument("--partial-fraction", type=float, metavar="F", help="fraction of partial clouds (default 0.5)")
    p.add_argument("--instances", type=int, metavar="N", help="shape instances to train on: the family's 24 "
                   "fixed ones, then more drawn held out from the test split (default 24)")
    p.set_defaults(func=_cmd_train_ndf)

    p = sub.add_parser("bench", help="run a benchmark and print its figures")
    p.add_argument("what", choices=BENCHES)
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="fewer trials (smoke test), not for reported figures")
    p.add_argument("--weights", action="append", metavar="LABEL=FOLDER",
                   help="ndf-designs: a design's weights folder (repeat; at least two)")
    p.add_argument("--seeds", type=int, default=20, help="sim: replay seeds per demo")
    p.add_argument("--problem", default=None,
                   help="planning: a task name or a .pddl file (default TableClearHard, from this checkout)")
    p.add_argument("--planning-seeds", type=int, default=4, help="planning: scenes (seeds 0..N-1)")
    p.add_argument("--threads", type=int, default=2, help="planning: torch CPU threads")
    p.add_argument("--toolhang-seeds", type=int, default=6, help="toolhang: scenes (seeds 0..N-1)")
    p.set_defaults(func=_cmd_bench)

    add_demo_commands(sub)

    p = sub.add_parser("solve", help="plan a PDDL problem in its simulated scene, execute it, report success")
    p.add_argument("problem", help="a problems/*.pddl file (its .scene.json beside it)")
    p.add_argument("--seed", type=int, default=0, help="scene layout and held-out instances")
    p.add_argument("--method", default="ours", type=_method_name, help=METHOD_HELP)
    p.add_argument("--planner", default="fast-downward", help="skeleton planner: fast-downward or symk")
    p.add_argument("--noise-cm", type=float, default=0.0, help="camera depth noise sigma (cm)")
    p.add_argument("--gif", default=None, help="write an animation of the execution here")
    p.add_argument("--json", default=None, help="write status, success, skeleton, chosen_demos, timings")
    p.add_argument("--no-execute", action="store_true", help="plan only")
    p.add_argument("--replan", type=int, default=0,
                   help="closed loop: replan up to N times where a skill's effect is not seen (0: open loop)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (default 1: on 2 shared cores more threads stall; 0 = torch's choice)")
    p.add_argument("--grasp", default="constraint", choices=("constraint", "friction"), help=GRASP_HELP)
    p.set_defaults(func=_cmd_solve)

    p = sub.add_parser("eval", help="run seeded trials of one method on one task, one JSON line per trial (resumes)")
    p.add_argument("--task", required=True,
                   help="MugPicking, MugInsertion, TableClear, TableClearHard, ToolHang or a problems/*.pddl")
    p.add_argument("--method", default="ours", type=_method_name, help=METHOD_HELP)
    p.add_argument("--trials", type=int, default=20, help="trials (with --split report: the first N report seeds)")
    p.add_argument("--split", default="dev", choices=("dev", "report"),
                   help="seed block (nodtamp.evaluate): dev = development seeds 0-999 from --seed; report = the "
                        "20 report seeds every results cell uses (no --seed)")
    p.add_argument("--seed", type=int, default=None,
                   help="dev split: first seed (default 0; trial i uses seed + i; must stay out of the report seeds)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--ray", default=None, metavar="auto|ADDRESS",
                   help="run the trials on a Ray cluster instead (needs nodtamp[ray]): auto or HOST:PORT")
    p.add_argument("--noise-cm", type=float, default=0.0, help="camera depth noise sigma (cm)")
    p.add_argument("--replan", type=int, default=0,
                   help="closed loop: replan up to N times where a skill's effect is not seen (0: open loop)")
    p.add_argument("--grasp", default="constraint", choices=("constraint", "friction"), help=GRASP_HELP)
    p.add_argument("--ndf-weights", default=None, metavar="FOLDER",
                   help="plan with the descriptor-field weights in FOLDER (categories it lacks: the shipped ones)")
    p.add_argument("--layouts", default="all", choices=("all", "reach"),
                   help="which checks may reject a drawn layout: all (the benchmarks') or reach (footprints and "
                        "the robot's reach only: the demonstrated-approach check waived)")
    p.add_argument("--out", default=None, help="JSONL file (default results/TASK_METHOD.jsonl)")
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser("campaign", help="every results cell at one commit on the report seeds, then the report "
                                        "(resumes; nodtamp.campaign)")
    p.add_argument("--out", default="results/full", help="the campaign folder (one commit per folder)")
    p.add_argument("--trials", type=int, default=20, help="report seeds per cell")
    p.add_argument("--workers", type=int, default=2, help="local worker processes per cell")
    p.add_argument("--only", default=None, metavar="TEXT", help="only the cells whose file name contains TEXT")
    p.add_argument("--list", action="store_true", help="list the cells and the trials the folder holds; run nothing")
    p.add_argument("--allow-dirty", action="store_true",
                   help="run from a checkout with uncommitted changes (its trials record only the commit)")
    p.set_defaults(func=_cmd_campaign)

    p = sub.add_parser("report", help="tables and plots (docs/RESULTS.md) from nodtamp eval JSONL files")
    p.add_argument("results", help="folder with *.jsonl trial files")
    p.add_argument("--out", default="docs/RESULTS.md")
    p.add_argument("--json", default=None, help="write success/trials/noise/runtime figures here")
    p.add_argument("--readme", default=None, metavar="PATH",
                   help="also rewrite the results block of this Markdown file (e.g. README.md)")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("demo", help="the main job: the most complete pipeline that exists")
    p.add_argument("--out", default="demo_out")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except NodTampError as exc:
        print(f"nodtamp: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
