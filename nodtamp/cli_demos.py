"""The ``nodtamp`` commands that make and extend domains from demonstrations: record-demos, record-demo,
add-demo, emit-domain (:func:`add_demo_commands` adds them to the command line's subparsers).

Each command imports what it runs when it runs, so ``nodtamp --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# The procedural families nodtamp trains descriptor fields on (``nodtamp train-ndf --category``).
CATEGORIES = ("mug", "bowl", "bin", "cabinet", "stand", "frame", "tool")


def _cmd_add_demo(args: argparse.Namespace) -> int:
    """Validate and segment a recorded demo, train (or ask to train) a missing descriptor field, copy the
    demo into DOMAIN/demos and re-emit DOMAIN/domain.pddl + domain.json; print the new operators."""
    from nodtamp.errors import InvalidInputError
    from nodtamp.planning.domain_update import add_demo, train_command

    src = Path(args.file)
    missing = [str(p) for p in (src.with_suffix(".npz"), src.with_suffix(".json")) if not p.exists()]
    if missing:
        raise InvalidInputError("demo file", ", ".join(missing) + " missing", "a <demo>.npz with its <demo>.json")
    if not (Path(args.domain) / "symbolic.json").exists():
        raise InvalidInputError("domain", args.domain, "a domain folder with a symbolic.json (e.g. domains/tabletop)")

    def train(category: str) -> None:
        if category not in CATEGORIES:
            raise InvalidInputError(
                f"category {category!r} to train", category,
                f"a procedural family nodtamp trains on: {', '.join(CATEGORIES)}",
            )
        if not args.train:
            if args.no_train or not sys.stdin.isatty():
                raise _Declined(category)
            answer = input(f"no descriptor field for {category!r}: run `{train_command(category)} "
                           f"--steps {args.steps}` now (tens of minutes on a CPU)? [y/N] ")
            if answer.strip().lower() not in ("y", "yes"):
                raise _Declined(category)
        from nodtamp.ndf.training_run import train_ndf

        train_ndf(category, args.steps, threads=args.threads)

    try:
        update = add_demo(args.domain, src, train=train)
    except _Declined as d:
        from nodtamp.planning.domain_update import MissingWeightsError

        raise MissingWeightsError(str(src.with_suffix(".npz")), [d.category]) from None
    print(f"demo {update.demo}: skills {', '.join(update.skills)}")
    for op in update.domain.operators:
        tag = "new" if op.name in update.added_operators else "changed" if op.name in update.changed_operators else ""
        if tag:
            print(f"{tag} operator {op.name}: {op.relation}, demos {', '.join(op.labels)}")
    if not (update.added_operators or update.changed_operators):
        print("no operator changed")
    for path in update.written:
        print(f"wrote {path}")
    return 0


class _Declined(Exception):
    def __init__(self, category: str):
        self.category = category


def _cmd_emit_domain(args: argparse.Namespace) -> int:
    """Emit DOMAIN/domain.pddl + domain.json from the demos' skills and DOMAIN/symbolic.json."""
    from nodtamp.planning.emit import (
        DEFAULT_SYMBOL_THRESHOLD,
        build_domain,
        constraint_groups,
        format_distance_table,
        write_domain,
    )
    from nodtamp.skills import SkillLibrary

    threshold = DEFAULT_SYMBOL_THRESHOLD if args.threshold is None else args.threshold
    library = SkillLibrary.from_domain(args.domain)
    domain = build_domain(args.domain, library=library, threshold=threshold)
    for group in constraint_groups(library, threshold):
        print(format_distance_table(group))
    for sym in domain.symbols:
        print(f"{sym.name}: " + ", ".join(f"{lab}.{kind}[{i}]" for lab, kind, i in sym.members))
    for path in write_domain(domain):
        print(f"wrote {path}")
    return 0


def _cmd_record_demos(args: argparse.Namespace) -> int:
    from nodtamp.tasks.demonstrator import record_demos

    for path in record_demos(Path(args.out), args.seed, names=args.names, gui=args.gui):
        print(f"wrote {path}")
    return 0


def _load_script(path: Path) -> object:
    """The demonstrator script module at ``path`` (``demonstrate(view)``, ``SKILLS``, optional ``NAME`` and
    ``GOAL``)."""
    import importlib.util

    from nodtamp.errors import InvalidInputError

    if path.suffix != ".py" or not path.is_file():
        raise InvalidInputError("demo script", str(path), "an existing .py file defining demonstrate(view) and SKILLS")
    spec = importlib.util.spec_from_file_location(f"nodtamp_demo_script_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    try:
        spec.loader.exec_module(module)  # type: ignore[union-attr]
    except Exception as e:
        raise InvalidInputError(
            "demo script", f"{path} ({type(e).__name__}: {e})", "a script that imports cleanly"
        ) from e
    for attr in ("demonstrate", "SKILLS"):
        if not hasattr(module, attr):
            raise InvalidInputError(
                f"demo script {path}", f"no {attr}", "a module with demonstrate(view) (yielding MoveTo / MoveBy / "
                "Grip commands) and SKILLS (one label per gripper switch)",
            )
    return module


def _cmd_record_demo(args: argparse.Namespace) -> int:
    from nodtamp.skills.demo import save_demo
    from nodtamp.tasks.demo_session import DemoSession

    script = _load_script(Path(args.script))
    name = args.name or getattr(script, "NAME", None) or Path(args.script).stem
    with DemoSession.from_spec(args.scene, seed=args.seed, gui=args.gui) as session:
        session.run(script.demonstrate(session.view))  # type: ignore[attr-defined]
        demo = session.finish(name, script.SKILLS, goal=getattr(script, "GOAL", None))  # type: ignore[attr-defined]
    for path in save_demo(demo, args.out):
        print(f"wrote {path}")
    print(f"add it to a domain with: nodtamp add-demo DOMAIN {Path(args.out) / (name + '.npz')}")
    return 0


def add_demo_commands(sub: argparse._SubParsersAction) -> None:
    """Add add-demo, emit-domain, record-demos and record-demo to the ``nodtamp`` subparsers ``sub``."""
    p = sub.add_parser("add-demo", help="extend a domain with the skills of a recorded demo (re-emits the domain)")
    p.add_argument("domain", help="domain folder, e.g. domains/tabletop")
    p.add_argument("file", help="the demo's .npz (its .json beside it)")
    train = p.add_mutually_exclusive_group()
    train.add_argument("--train", action="store_true", help="train a missing descriptor field without asking")
    train.add_argument("--no-train", action="store_true", help="fail (with the train command) instead of asking")
    p.add_argument("--steps", type=int, default=2000, help="training steps for a missing field")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads for training")
    p.set_defaults(func=_cmd_add_demo)

    p = sub.add_parser("emit-domain", help="write DOMAIN/domain.pddl (+ domain.json) from its demos and symbolic.json")
    p.add_argument("domain", help="domain folder, e.g. domains/tabletop")
    p.add_argument("--threshold", type=float, default=None,
                   help="constraint-symbol clustering threshold (NDF feature distance; default 0.6, see "
                        "nodtamp.planning.emit)")
    p.set_defaults(func=_cmd_emit_domain)

    p = sub.add_parser("record-demos", help="record the scripted tabletop demonstrations in PyBullet")
    p.add_argument("--out", default="domains/tabletop/demos")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--names", nargs="*", default=None, help="subset of demos (default: all)")
    p.add_argument("--gui", action="store_true")
    p.set_defaults(func=_cmd_record_demos)

    p = sub.add_parser("record-demo", help="record a demonstration you script, in a scene you describe")
    p.add_argument("scene", help="a scene spec (.scene.json, the problems/ format) to record in")
    p.add_argument("script", help="a .py file with demonstrate(view) yielding MoveTo/MoveBy/Grip, and SKILLS")
    p.add_argument("--out", default=".", help="folder for <name>.npz + <name>.json")
    p.add_argument("--name", default=None, help="demo name (default: the script's NAME, else its file name)")
    p.add_argument("--seed", type=int, default=0, help="layout seed within the spec's ranges")
    p.add_argument("--gui", action="store_true")
    p.set_defaults(func=_cmd_record_demo)
