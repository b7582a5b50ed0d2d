"""Command line: ``python main.py COMMAND ...`` (``--help`` on each command).

Every error a user can cause ends in one line on stderr and exit status 2; an unexpected
failure says it is a bug, in one line, with exit status 1 (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from app.core.errors import InputError

EXIT_USAGE = 2
EXIT_BUG = 1
# Modules that add commands (``register(subparsers, common)``), e.g. capture and landmarks.
PLUGIN_COMMANDS = ("app.commands.capture", "app.commands.landmarks", "app.commands.openings")


def _progress_bar(total: int, desc: str, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="expr", file=sys.stderr,
                disable=quiet or total <= 1, leave=False)


def _targets(args) -> list:
    """(mesh, landmarks) pairs from the command line, or the bundled characters."""
    from app.core.resources import default_target_meshes

    meshes = args.mesh or default_target_meshes()
    if not meshes:
        raise InputError("no target mesh given and no bundled characters found")
    lms = args.landmarks or []
    if lms and len(lms) != len(meshes):
        raise InputError(f"got {len(meshes)} meshes but {len(lms)} landmark files: give one "
                         "landmark file per mesh, or none to use <mesh>.landmarks.json")
    return [(m, lms[i] if lms else None) for i, m in enumerate(meshes)]


def _residuals(args, library):
    """``--residuals NPZ``: the capture's per-vertex residuals, ``(base landmarks, fields)``,
    or ``None``; a file with none for the library's expressions is an error."""
    if not args.residuals:
        return None
    from app.model.capture import load_residuals

    residuals = load_residuals(args.residuals)
    known = [e.name for e in library.expressions if e.name in residuals[1]]
    if not known:
        raise InputError(f"{args.residuals}: no residual for any expression of the library "
                         f"(it has {', '.join(sorted(residuals[1])) or 'none'})")
    if not args.quiet:
        print(f"per-vertex residual (not rules) added to: {', '.join(known)}", file=sys.stderr)
    return residuals


def cmd_clone(args) -> int:
    from app.jobs import clone_to_target, export_target, load_character, load_default_or
    from app.jobs import write_report as write_json_report

    library = load_default_or(args.library)
    names = args.expression or None
    if names:
        for n in names:
            library.expression(n)
    residuals = _residuals(args, library)
    # Load every target first: a bad file is reported before any long work starts.
    chars = [load_character(mesh, lms) for mesh, lms in _targets(args)]
    n_expr = len(names) if names else len(library.expressions)
    total = n_expr * len(chars)
    out_dir = Path(args.out)
    results = []
    bar = _progress_bar(total, "cloning", args.quiet)
    try:
        for k, char in enumerate(chars):

            def tick(done, _total, label):
                bar.n = done
                bar.set_postfix_str(label, refresh=True)

            res = clone_to_target(library, char, names, tick, offset=k * n_expr, total=total,
                                  residuals=residuals)
            bar.n = (k + 1) * n_expr
            bar.refresh()
            written = export_target(res, out_dir, glb=not args.no_glb, obj=args.obj,
                                    ply=args.ply)
            results.append(res)
            if not args.quiet:
                bad = [c.expression for c in res.clones if not c.ok]
                note = f"; not within tolerance: {', '.join(bad)}" if bad else ""
                more = f" (+{len(written) - 1} files)" if len(written) > 1 else ""
                first = str(written[0]) if written else "no files"
                bar.write(f"{char.name}: {len(res.clones)} expressions -> {first}{more}{note}",
                          file=sys.stderr)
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
            worst = max((abs(r.error) / r.tolerance for r in c.residuals if not r.refused),
                        default=0.0)
            refused = sum(1 for r in c.residuals if r.refused)
            flag = "ok " if c.ok else "off"
            extra = f", {refused} refused" if refused else ""
            extra += ", + per-vertex residual" if c.residual else ""
            print(f"  {flag} {res.character.name:>18} {c.expression:<22} "
                  f"{len(c.residuals):3d} measures, worst {worst:5.2f} x tolerance{extra}, "
                  f"solve {1000 * c.solve_seconds:6.1f} ms")


def cmd_apply(args) -> int:
    from app.io.meshes import write_glb, write_obj, write_ply
    from app.jobs import apply_to, load_character, load_default_or

    if not math.isfinite(args.intensity):
        raise InputError(f"--intensity must be a finite number, got {args.intensity}")
    library = load_default_or(args.library)
    char = load_character(args.mesh, args.landmarks)
    verts = apply_to(library, char, args.expression, args.intensity, not args.rules_only)
    note = ""
    if args.residuals:
        from app.model.capture import load_residuals, transfer_residual

        lms, fields = load_residuals(args.residuals)
        if args.expression not in fields:
            raise InputError(f"{args.residuals}: no residual for {args.expression!r} (it has "
                             f"{', '.join(sorted(fields)) or 'none'})")
        verts = verts + args.intensity * transfer_residual(fields[args.expression], lms, char)
        note = " (+ per-vertex residual, not rules)"
    out = Path(args.out)
    mesh = char.mesh.with_vertices(verts)
    ext = out.suffix.lower()
    if ext == ".obj":
        write_obj(out, mesh)
    elif ext == ".ply":
        write_ply(out, mesh)
    elif ext == ".glb":
        write_glb(out, char.mesh, [(args.expression, verts)])
    else:
        raise InputError(f"{out}: output must end in .obj, .ply or .glb")
    if not args.quiet:
        print(f"{char.name}: {args.expression} at intensity {args.intensity:g}{note} -> {out}")
    return 0


def cmd_measure(args) -> int:
    from app.deform.measures import is_length
    from app.jobs import load_character, load_default_or
    from app.model.cloning import NeutralValues

    library = load_default_or(args.library)
    char = load_character(args.mesh, args.landmarks)
    values = NeutralValues(char, library)
    rows, problems = [], {}
    for m in library.measures:
        missing = char.missing(m.landmarks)
        if missing:
            problems[m.name] = f"missing landmarks {', '.join(missing)}"
            continue
        try:
            rows.append((m, values[m.name]))
        except InputError as exc:
            problems[m.name] = str(exc)
    if args.json:
        doc = {"model": char.name, "iod": char.frame.scale,
               "measures": {m.name: v for m, v in rows}, "unavailable": problems}
        print(json.dumps(doc, indent=1))
        return 0
    print(f"{char.name}: {len(rows)} measures (inter-ocular distance {char.frame.scale:.4g})")
    for m, v in rows:
        unit = f"{v / char.frame.scale:8.3f} iod" if is_length(m.kind) else \
            f"{math.degrees(v):8.2f} deg"
        print(f"  {m.name:<28} {m.kind:<11} {' '.join(m.landmarks):<18} {v:12.5g} {unit}")
    for name, why in problems.items():
        print(f"  {name:<28} unavailable: {why}")
    return 0


def cmd_record(args) -> int:
    from app.jobs import load_character, load_default_or
    from app.model.cloning import record_library
    from app.model.library import save_library

    library = load_default_or(args.library)
    base = load_character(args.mesh, args.landmarks)
    lib, refused = record_library(library, base)
    save_library(args.out, lib)
    if not args.quiet:
        for why in refused.values():
            print(f"refused: {why}", file=sys.stderr)
        print(f"recorded {len(lib.expressions)} expressions on {base.name} -> {args.out}")
    return 0


def cmd_render(args) -> int:
    from app.core.resources import DEFAULT_BASE_MESH
    from app.jobs import load_character, load_default_or

    try:
        from app.render.sheets import render_contact_sheet
    except ImportError as exc:  # VTK missing its system libraries
        raise InputError(f"off-screen rendering is not available: {exc}") from None
    library = load_default_or(args.library)
    base = load_character(args.base or DEFAULT_BASE_MESH, args.base_landmarks)
    targets = [load_character(m, lm) for m, lm in _targets(args)] if not args.base_only else []
    names = args.expression or library.expression_names()
    residuals = _residuals(args, library)
    files = render_contact_sheet(library, base, targets, names, Path(args.out),
                                 per_model=not args.no_per_model, size=args.cell,
                                 quiet=args.quiet, region=args.region, residuals=residuals)
    if not args.quiet:
        for f in files:
            print(f)
    return 0


def cmd_validate(args) -> int:
    from app.model.landmarks import load_landmarks
    from app.model.library import load_library
    from app.model.schema import read_json

    doc = read_json(args.file)
    fmt = doc.get("format") if isinstance(doc, dict) else None
    if fmt == "expression-cloning/library":
        lib = load_library(args.file)
        print(f"{args.file}: library '{lib.name}' with {len(lib.measures)} measures and "
              f"{len(lib.expressions)} expressions: valid")
    elif fmt == "expression-cloning/landmarks":
        lms = load_landmarks(args.file)
        print(f"{args.file}: {len(lms)} landmarks: valid")
    else:
        raise InputError(f"{args.file}: $.format: not a library or landmark document "
                         f"(format is {fmt!r})")
    return 0


def cmd_ui(args) -> int:
    from app.ui.launch import launch

    return launch(args)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="main.py",
        description="Expression cloning by anthropometric proportions and moving influence "
                    "zones. With no command, starts the desktop application.")
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def common(sp, targets=False):
        sp.add_argument("--library", help="expression library JSON (default: the bundled one)")
        sp.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
        if targets:
            sp.add_argument("--mesh", nargs="+", metavar="MESH",
                            help="target mesh(es): OBJ, PLY, STL, OFF, VTK, VTP, glTF, GLB "
                                 "(default: the bundled characters)")
            sp.add_argument("--landmarks", nargs="+", metavar="JSON",
                            help="landmark file per mesh (default: <mesh>.landmarks.json)")
        return sp

    c = common(sub.add_parser(
        "clone", help="clone the library onto target(s): GLB with morph targets + report",
        description="Clone every expression (or those named) onto each target and write "
                    "<target>.glb with one named morph target per expression, optional "
                    "OBJ/PLY per expression, and a JSON report of per-measure residuals."),
        targets=True)
    c.add_argument("--out", default="out", help="output folder (default: out)")
    c.add_argument("--expression", nargs="+", metavar="NAME", help="only these expressions")
    c.add_argument("--obj", action="store_true", help="also write one OBJ per expression")
    c.add_argument("--ply", action="store_true", help="also write one PLY per expression")
    c.add_argument("--no-glb", action="store_true", help="do not write the GLB")
    c.add_argument("--report", help="report path (default: OUT/clone_report.json)")
    c.add_argument("--residuals", metavar="NPZ",
                   help="add the per-vertex residuals of a capture (capture --residual writes "
                        "<library>.residuals.npz) after the zones: not rules, off by default")
    c.set_defaults(func=cmd_clone)

    a = common(sub.add_parser("apply", help="one expression at an intensity -> OBJ/PLY/GLB"))
    a.add_argument("--mesh", required=True, help="the model's mesh")
    a.add_argument("--landmarks", help="its landmarks (default: <mesh>.landmarks.json)")
    a.add_argument("--expression", required=True, help="expression name")
    a.add_argument("--intensity", type=float, default=1.0,
                   help="scales every zone's amount (default 1)")
    a.add_argument("--rules-only", action="store_true",
                   help="evaluate the rules on the model without the cloning solve")
    a.add_argument("--out", required=True, help="output mesh (.obj, .ply or .glb)")
    a.add_argument("--residuals", metavar="NPZ",
                   help="add the expression's per-vertex residual from a capture (capture "
                        "--residual), scaled by the intensity: not rules, off by default")
    a.set_defaults(func=cmd_apply)

    m = common(sub.add_parser("measure", help="neutral measures of a landmarked model"))
    m.add_argument("--mesh", required=True)
    m.add_argument("--landmarks", help="default: <mesh>.landmarks.json")
    m.add_argument("--json", action="store_true", help="print JSON")
    m.set_defaults(func=cmd_measure)

    r = common(sub.add_parser("record", help="record the library's proportions on a base"))
    r.add_argument("--mesh", required=True, help="the base mesh")
    r.add_argument("--landmarks", help="default: <mesh>.landmarks.json")
    r.add_argument("--out", required=True, help="the recorded library JSON")
    r.set_defaults(func=cmd_record)

    s = common(sub.add_parser("render", help="contact sheet of every expression (off-screen)"),
               targets=True)
    s.add_argument("--out", default="docs/expressions.png", help="the sheet PNG")
    s.add_argument("--base", help="base mesh (default: the bundled base face)")
    s.add_argument("--base-landmarks", help="base landmarks (default: beside the mesh)")
    s.add_argument("--base-only", action="store_true", help="render only the base")
    s.add_argument("--expression", nargs="+", metavar="NAME", help="only these expressions")
    s.add_argument("--cell", type=int, default=220, help="cell size in pixels")
    s.add_argument("--no-per-model", action="store_true", help="skip the per-model images")
    s.add_argument("--region", choices=("face", "mouth", "eyes"), default="face",
                   help="frame every cell on the whole face (default) or a close-up of the "
                        "mouth or the eyes")
    s.add_argument("--residuals", metavar="NPZ",
                   help="add a capture's per-vertex residuals (capture --residual) after the "
                        "zones, as clone --residuals does; the rows say '+ residual'")
    s.set_defaults(func=cmd_render)

    v = sub.add_parser("validate", help="check a library or landmark JSON document")
    v.add_argument("file")
    v.set_defaults(func=cmd_validate)

    # Commands that live in their own modules: each has register(sub, common).
    import importlib

    for module in PLUGIN_COMMANDS:
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            continue
        mod.register(sub, common)

    u = sub.add_parser("ui", help="start the desktop application (the default)")
    u.add_argument("project", nargs="?", help="a project file to open")
    u.set_defaults(func=cmd_ui)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        args.command, args.func, args.project = "ui", cmd_ui, None
    try:
        return args.func(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, unless asked for the traceback
        if args.debug:
            raise
        print(f"internal error ({type(exc).__name__}: {exc}); rerun with --debug and report it",
              file=sys.stderr)
        return EXIT_BUG
