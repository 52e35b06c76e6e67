"""``casnet-warp robots``: list the registered robots, show one, export one as MJCF or URDF.

    casnet-warp robots list [--family F] [--split train|test|ood]
    casnet-warp robots show NAME|FILE [--inertia-from-geometry] [--lock J...] [--floating]
    casnet-warp robots export NAME|FILE --format mjcf|urdf -o PATH
    casnet-warp robots survey PATH...   # which robot files under PATH load, vs MuJoCo

NAME is a registered robot (``Reacher-v21``); FILE a ``.xml``/``.mjcf``/``.urdf`` robot file,
read with :func:`robots.io.load_robot`. Bad names, files or options raise ``ValueError`` /
``FileNotFoundError``, which ``casnet_warp.cli.main`` turns into a message and exit code 2.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from robots.dov import dov_vector
from robots.model import Robot

SPLIT_CHOICES = ("train", "test", "ood")


def add_parser(sub) -> argparse.ArgumentParser:
    """Register ``robots`` and its actions on the ``casnet-warp`` subparsers."""
    parser = sub.add_parser(
        "robots",
        help="list, show and export robots (registered or from MJCF/URDF files)",
        description="List the registered robot families, show a robot's morphology, or export "
        "a robot as MJCF or URDF.",
    )
    actions = parser.add_subparsers(dest="robots_action", metavar="ACTION")

    p = actions.add_parser("list", help="table of registered robots")
    p.add_argument("--family", help="only this family (reacher, crawler, manipulator)")
    p.add_argument("--split", help=f"only this split ({', '.join(SPLIT_CHOICES)})")
    p.set_defaults(func=cmd_list)

    p = actions.add_parser("show", help="a robot's limbs, links, joints and actuators")
    p.add_argument("robot", metavar="NAME|FILE", help="registered name or robot file")
    add_reader_options(p)
    p.set_defaults(func=cmd_show)

    p = actions.add_parser("export", help="write a robot as MJCF or URDF")
    p.add_argument("robot", metavar="NAME|FILE", help="registered name or robot file")
    p.add_argument("--format", help="mjcf or urdf (default: from the output suffix)")
    p.add_argument("-o", "--output", required=True, help="output file")
    add_reader_options(p)
    p.set_defaults(func=cmd_export)

    p = actions.add_parser("survey", help="which robot files under PATHs load (kinematics "
                                          "checked against MuJoCo's compile)")
    p.add_argument("paths", nargs="+", metavar="PATH", help="robot files or folders")
    p.add_argument("--floating", action="store_true",
                   help="read URDF bases as floating (legged robots)")
    p.add_argument("--inertia-from-geometry", action="store_true",
                   help="estimate missing URDF inertials from collision/visual primitives")
    p.add_argument("--root", metavar="DIR",
                   help="a folder enclosing every surveyed file that their file references "
                        "may reach (e.g. the repositories' checkouts); default: each file's "
                        "own folder (tree)")
    p.add_argument("-v", "--verbose", action="store_true", help="also print import notes")
    p.set_defaults(func=cmd_survey)

    def no_action(args: argparse.Namespace) -> int:
        parser.print_help(sys.stderr)
        return 2

    parser.set_defaults(func=no_action)
    return parser


# --- resolving a robot ---------------------------------------------------------------------------


def add_reader_options(p: argparse.ArgumentParser) -> None:
    """The robot-file reader options (``reader_options(args)`` collects them)."""
    p.add_argument("--inertia-from-geometry", action="store_true",
                   help="URDF links without <inertial>: estimate mass and inertia from their "
                        "collision (else visual) boxes, cylinders and spheres at 1000 kg/m^3")
    p.add_argument("--fix-joint", action="append", default=[], metavar="JOINT",
                   help="URDF: read this joint as fixed at 0 (e.g. gripper fingers); repeat")
    p.add_argument("--lock", nargs="+", action="extend", default=[], metavar="JOINT",
                   help="MJCF or URDF: lock these joints at their reference position, their "
                        "bodies fused as fixed joints' are (a fixed-base arm's prismatic "
                        "fingers are locked by default, with a note)")
    p.add_argument("--floating", action="store_true",
                   help="URDF: the base floats (legged robots; URDF has no free joint)")
    p.add_argument("--root", metavar="DIR",
                   help="a folder enclosing the robot file that its file references (MJCF "
                        "meshdir/include/textures, URDF meshes) may reach; default: only the "
                        "file's own folder (tree)")


def reader_options(args: argparse.Namespace) -> dict:
    """Keyword arguments of :func:`robots.io.load_robot` from the reader options."""
    opts: dict = {}
    if getattr(args, "inertia_from_geometry", False):
        opts["inertia_from_geometry"] = True
    if getattr(args, "fix_joint", None):
        opts["fixed_joints"] = tuple(args.fix_joint)
    if getattr(args, "lock", None):
        opts["lock"] = tuple(args.lock)
    if getattr(args, "floating", False):
        opts["floating"] = True
    if getattr(args, "root", None):
        opts["root"] = args.root
    return opts


def resolve_robot(ref: str, **options) -> Robot:
    """A registered robot by name, or the robot in a file (by path or robot-file suffix);
    ``options`` go to :func:`robots.io.load_robot`."""
    from robots.io import MJCF_SUFFIXES, URDF_SUFFIXES, load_robot

    path = Path(ref)
    if path.suffix.lower() in MJCF_SUFFIXES + URDF_SUFFIXES or path.is_file():
        return load_robot(path, **options)
    if options:
        raise ValueError(f"{', '.join('--' + k.replace('_', '-') for k in options)} apply to "
                         f"robot files only, not to the registered robot {ref!r}")
    from robots import registry

    try:
        return registry.get(ref)
    except KeyError as exc:  # a message, not a quoted KeyError repr
        raise ValueError(exc.args[0] if exc.args else f"unknown robot {ref!r}") from None


def _split_of(robot: Robot) -> str:
    if robot.split is not None:
        return robot.split
    return "ood" if robot.tags.get("ood") else "-"


# --- list ----------------------------------------------------------------------------------------


def _table(headers: list[str], rows: list[list[str]], right: set[int]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
              for i, h in enumerate(headers)]

    def fmt(cells: list[str]) -> str:
        return "  ".join(c.rjust(w) if i in right else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True))).rstrip()

    lines = [fmt(headers), fmt(["-" * w for w in widths])]
    lines += [fmt(r) for r in rows]
    return "\n".join(lines)


def cmd_list(args: argparse.Namespace) -> int:
    from robots import registry

    if args.split is not None and args.split not in SPLIT_CHOICES:
        raise ValueError(f"unknown split {args.split!r}: use one of {', '.join(SPLIT_CHOICES)}")
    try:
        names = registry.names(family=args.family, split=args.split)
    except KeyError as exc:
        raise ValueError(exc.args[0] if exc.args else str(exc)) from None
    rows = []
    for name in names:
        r = registry.get(name)
        rows.append([r.name, r.family, _split_of(r), str(r.dof), str(r.n_legs if
                     r.base.floating else 0)])
    print(_table(["name", "family", "split", "DOF", "legs"], rows, right={3, 4}))
    print(f"{len(rows)} robot{'s' if len(rows) != 1 else ''}")
    return 0


# --- show ----------------------------------------------------------------------------------------


def _g(x: float) -> str:
    return f"{x:.6g}"


def _vec(v) -> str:
    return "(" + ", ".join(_g(float(x)) for x in v) + ")"


def _dov_line(robot: Robot) -> str:
    try:
        vec = np.asarray(dov_vector(robot), dtype=np.float64)
    except (ValueError, KeyError) as exc:
        return f"DOV vector: not defined ({exc})"
    return f"DOV vector ({vec.size}): " + np.array2string(
        vec, precision=4, separator=", ", max_line_width=96
    )


def describe_robot(robot: Robot) -> str:
    """Human-readable description of a robot (what ``robots show`` prints)."""
    o, b = robot.options, robot.base
    lines = [
        f"{robot.name}  (family {robot.family}, split {_split_of(robot)})",
        f"  DOF {robot.dof}, actuators {robot.nu}, limbs {len(robot.limbs)}",
        "  base: " + ("floating torso" if b.floating else "fixed")
        + f" at {_vec(b.pos)}, radius {_g(b.radius)}"
        + (f", mass {_g(b.inertial.mass)} kg" if b.inertial is not None else ""),
        f"  options: timestep {_g(o.timestep)} s, {o.integrator}, frame skip {o.frame_skip}, "
        f"gravity {_vec(o.gravity)}, ground {'yes' if o.ground else 'no'}",
    ]
    headers = ["link", "length", "axis", "range", "damping", "friction", "armature", "gear",
               "ctrlrange", "mass"]
    for limb in robot.limbs:
        lines.append(f"  limb {limb.name}: at {_vec(limb.base_pos)}, tip offset "
                     f"{_g(limb.tip_offset)}, tip site {limb.tip_site}")
        rows = []
        for lk in limb.links:
            j, a = lk.joint, lk.actuator
            rng = "unlimited" if j.range is None else f"[{_g(j.range[0])}, {_g(j.range[1])}]"
            rows.append([
                lk.name, _g(lk.length), _vec(j.axis), rng, _g(j.damping), _g(j.frictionloss),
                _g(j.armature), "passive" if a is None else _g(a.gear),
                "-" if a is None else f"[{_g(a.ctrlrange[0])}, {_g(a.ctrlrange[1])}]",
                _g(lk.mass_properties().mass),
            ])
        table = _table(headers, rows, right={1, 4, 5, 6, 7, 9})
        lines += ["    " + ln for ln in table.splitlines()]
    lines.append("  ranges in rad (span in deg: " + ", ".join(
        "-" if math.isinf(lk.joint.span) else _g(math.degrees(lk.joint.span))
        for lk in robot.links) + ")")
    tags = {k: v for k, v in robot.tags.items() if k != "import_notes"}
    if tags:
        lines.append("  tags: " + ", ".join(f"{k}={v!r}" for k, v in sorted(tags.items())))
    for note in robot.tags.get("import_notes", []):
        lines.append(f"  note: {note}")
    lines.append("  " + _dov_line(robot))
    return "\n".join(lines)


def cmd_show(args: argparse.Namespace) -> int:
    print(describe_robot(resolve_robot(args.robot, **reader_options(args))))
    return 0


def cmd_survey(args: argparse.Namespace) -> int:
    from robots.corpus import survey

    entries = survey(args.paths, floating=True if args.floating else None,
                     inertia_from_geometry=args.inertia_from_geometry, root=args.root)
    if not entries:
        raise ValueError(f"no .urdf / .xml robot files under {args.paths}")
    rows = []
    for e in entries:
        if e.status == "loads":
            kin = "-" if e.kinematics_error is None else f"{e.kinematics_error:.1e}"
            if e.reference_error:
                kin += " (MuJoCo refuses the file's inertias: " + e.reference_error[:50] + ")"
            what = f"DOF {e.dof}, limbs {list(e.limbs)}"
            exp = "-" if e.export_error is None else f"{e.export_error:.1e}"
            names = "kept" if not e.renamed else "; ".join(e.renamed)
        else:
            kin, what = "-", e.reason.split(": ", 1)[-1]
            exp = names = "-"
        rows.append([e.path, e.status, what, kin, exp, names])
        if args.verbose:
            rows += [["", "", "note: " + n, "", "", ""] for n in e.notes]
    print(_table(["file", "status", "robot / reason", "kinematics vs MuJoCo (m)",
                  "export vs MuJoCo (m)", "names through export"], rows, right=set()))
    n_ok = sum(e.status == "loads" for e in entries)
    worst = max((e.kinematics_error for e in entries if e.kinematics_error is not None),
                default=None)
    exported = [e for e in entries if e.export_error is not None and e.export_error <= 1e-5
                and not e.renamed]
    print(f"{n_ok} of {len(entries)} files load, {len(entries) - n_ok} refused"
          + (f"; largest kinematics difference to MuJoCo {worst:.1e} m" if worst is not None
             else "")
          + f"; {len(exported)} load, export with every name kept and compile to the same "
            "body positions as MuJoCo's compile of the original (1e-5 m)")
    return 0


# --- export --------------------------------------------------------------------------------------


def cmd_export(args: argparse.Namespace) -> int:
    from robots.io import FORMATS, format_of, save_robot

    if args.format is not None and args.format not in FORMATS:
        raise ValueError(f"unknown format {args.format!r}: use one of {', '.join(FORMATS)}")
    out = Path(args.output)
    fmt = args.format or format_of(out)
    robot = resolve_robot(args.robot, **reader_options(args))
    save_robot(robot, out, fmt)
    print(f"wrote {robot.name} as {fmt.upper()} to {out}")
    if fmt == "urdf":
        from robots.urdf import export_notes

        for note in export_notes(robot):
            print(f"  note: {note}")
    return 0
