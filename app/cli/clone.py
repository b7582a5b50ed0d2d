"""``python main.py clone``: clone the library onto targets, a GLB per target and a report."""

from __future__ import annotations

import sys
from pathlib import Path

from app.cli.common import Command, progress_bar, read_residuals, read_targets


def add_arguments(c) -> None:
    c.add_argument("--out", default="out", help="output folder (default: out)")
    c.add_argument("--expression", nargs="+", metavar="NAME", help="only these expressions")
    c.add_argument("--obj", action="store_true", help="also write one OBJ per expression")
    c.add_argument("--ply", action="store_true", help="also write one PLY per expression")
    c.add_argument("--no-glb", action="store_true", help="do not write the GLB")
    c.add_argument("--report", help="report path (default: OUT/clone_report.json)")
    c.add_argument(
        "--residuals",
        metavar="NPZ",
        help="add the per-vertex residuals of a capture (capture --residual writes "
        "<library>.residuals.npz) after the zones: not rules, off by default",
    )
    c.add_argument(
        "--rename",
        metavar="MAP.json",
        help='rename the expressions for the output: a JSON object {"old": "new", ...}',
    )


def run(args) -> int:
    from app.jobs import clone_to_target, export_target, load_character, load_default_or
    from app.jobs import write_report as write_json_report

    library = load_default_or(args.library)
    if args.rename:
        from app.model.rename import load_name_map, rename_expressions

        library = rename_expressions(library, load_name_map(args.rename), args.rename)
    names = args.expression or None
    if names:
        for n in names:
            library.expression(n)
    residuals = read_residuals(args, library)
    # Load every target first: a bad file is reported before any long work starts.
    chars = [load_character(mesh, lms) for mesh, lms in read_targets(args)]
    n_expr = len(names) if names else len(library.expressions)
    total = n_expr * len(chars)
    out_dir = Path(args.out)
    results = []
    bar = progress_bar(total, "cloning", args.quiet)
    try:
        for k, char in enumerate(chars):

            def tick(done, _total, label):
                bar.n = done
                bar.set_postfix_str(label, refresh=True)

            res = clone_to_target(
                library, char, names, tick, offset=k * n_expr, total=total, residuals=residuals
            )
            bar.n = (k + 1) * n_expr
            bar.refresh()
            written = export_target(res, out_dir, glb=not args.no_glb, obj=args.obj, ply=args.ply)
            results.append(res)
            if not args.quiet:
                words = [(c.expression, c.verdict.word) for c in res.clones]
                note = "".join(
                    f"; {word}: {', '.join(n for n, w in words if w == word)}"
                    for word in ("broken", "weak")
                    if any(w == word for _, w in words)
                )
                more = f" (+{len(written) - 1} files)" if len(written) > 1 else ""
                first = str(written[0]) if written else "no files"
                bar.write(
                    f"{char.name}: {len(res.clones)} expressions -> {first}{more}{note}",
                    file=sys.stderr,
                )
    finally:
        bar.close()
    report = Path(args.report) if args.report else out_dir / "clone_report.json"
    write_json_report(report, results, library)
    if not args.quiet:
        _print_residual_summary(results)
        print(f"report: {report}")
    return 0


def _print_residual_summary(results) -> None:
    for res in results:
        for c in res.clones:
            worst = max(
                (abs(r.error) / r.tolerance for r in c.residuals if not r.refused), default=0.0
            )
            refused = sum(1 for r in c.residuals if r.refused)
            judged = c.verdict
            extra = f", {refused} refused" if refused else ""
            extra += ", + per-vertex residual" if c.residual else ""
            why = f": {'; '.join(judged.reasons)}" if judged.reasons else ""
            print(
                f"  {judged.word:<6} {res.character.name:>18} {c.expression:<22} "
                f"{len(c.residuals):3d} measures, worst {worst:5.2f} x tolerance{extra}, "
                f"solve {1000 * c.solve_seconds:6.1f} ms{why}"
            )


COMMAND = Command(
    "clone",
    help="clone the library onto target(s): GLB with morph targets + report",
    description="Clone every expression (or those named) onto each target and write "
    "<target>.glb with one named morph target per expression, optional "
    "OBJ/PLY per expression, and a JSON report of per-measure residuals.",
    add_arguments=add_arguments,
    run=run,
    targets=True,
)
