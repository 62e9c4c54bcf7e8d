"""`vrfighter rig check|list|show`: validate, list and print rig files.

- ``rig check FILE``: validate a rig file (every problem with its field, the drivers' judgement of
  its device tables from :mod:`vrfighter.rig.device_tables`), print a summary;
- ``rig list``: the shipped rig files;
- ``rig show FILE``: the rig file as the program reads it (normalised TOML).

Exit codes: 0 valid, 1 invalid rig file.
"""

from __future__ import annotations

import json
import sys


def register(sub) -> None:
    """Add ``rig check``, ``rig list`` and ``rig show`` to the subcommand parser ``sub``."""
    rig = sub.add_parser("rig", help="check, list or show rig files")
    rsub = rig.add_subparsers(dest="rig_command", metavar="ACTION")
    rsub.required = True
    check = rsub.add_parser("check", help="validate a rig file; every problem names its field")
    check.add_argument("file", metavar="FILE", nargs="?", help="a rig file, or a shipped rig's name")
    check.add_argument("--rig", dest="rig_file", metavar="FILE", help="the same as FILE (as `run --rig`)")
    check.add_argument("--json", action="store_true", help="print one JSON object")
    check.set_defaults(func=run_check)
    lst = rsub.add_parser("list", help="the shipped rig files")
    lst.add_argument("--json", action="store_true")
    lst.set_defaults(func=run_list)
    show = rsub.add_parser("show", help="print a rig file as the program reads it (normalised TOML)")
    show.add_argument("file", metavar="FILE", help="a rig file, or a shipped rig's name")
    show.set_defaults(func=run_show)


def summary(rig) -> dict:
    """A JSON-able overview of a loaded rig (what `rig check` prints)."""
    import numpy as np

    from vrfighter.rig.projection import eye_distance
    from vrfighter.rig.rigfile import DEVICE_FIELDS

    rest = rig.head.rest_position_m
    screens = []
    for s in rig.screens:
        screens.append({"name": s.name, "width_m": round(s.width_m, 6), "height_m": round(s.height_m, 6),
                        "pixels": list(s.pixels), "presenter": rig.presenter_of(s), "output": s.output,
                        "normal": np.round(s.normal, 6).tolist(),
                        "rest_head_distance_m": round(eye_distance(s.lower_left, s.lower_right, s.upper_left, rest), 4)})
    sig = rig.glasses.distance_signature_mm()
    return {
        "name": rig.name, "description": rig.description, "file": rig.source,
        "tracker": {"port": rig.tracker.port, "multicast_group": rig.tracker.multicast_group,
                    "calibration": rig.tracker.calibration, "glasses_body_id": rig.tracker.glasses_body_id,
                    "allowed_hosts": list(rig.tracker.allowed_hosts), "controller": rig.tracker.controller,
                    "accepted_senders": None if rig.tracker.resolved_sources is None
                    else list(rig.tracker.resolved_sources)},
        "glasses": {"markers": rig.glasses.count, "ipd_mm": rig.glasses.ipd_mm,
                    "signature_gap_mm": round(float(np.diff(sig).min()), 3) if len(sig) > 1 else None},
        "display": {"stereo": rig.display.stereo, "refresh_hz": rig.display.refresh_hz},
        "screens": screens,
        "devices": {name: getattr(rig.devices, name).enabled for name in DEVICE_FIELDS},
        "cluster": _cluster_summary(rig.cluster),
    }


def _cluster_summary(c) -> dict | None:
    if c is None:
        return None
    return {"master": c.master, "interface": c.bind_host, "state_port": c.state_port,
            "control_port": c.control_port, "barrier": c.barrier,
            "nodes": {n: list(s) for n, s in c.nodes.items()}, "curve": c.keys is not None}


def run_check(args) -> int:
    """``rig check``: exit 0 when valid (warnings allowed), 2 when the file is not (every problem
    named by its field, e.g. an ``allowed_hosts`` host name that does not resolve), 1 when a
    device table is."""
    from vrfighter.rig.device_tables import device_problems
    from vrfighter.rig.rigfile import RigFileError, load_rig

    args.file = args.file or getattr(args, "rig_file", None)
    if not args.file:
        print("error: rig check: give a rig file or shipped rig name (FILE or --rig FILE)", file=sys.stderr)
        return 2
    try:
        rig = load_rig(args.file)
    except RigFileError as err:
        if args.json:
            json.dump({"ok": False, "file": err.file, "line": err.line,
                       "problems": [{"field": p.field, "reason": p.reason} for p in err.problems],
                       "warnings": []}, sys.stdout, indent=2)
            sys.stdout.write("\n")
        else:
            print(str(err), file=sys.stderr)
        return 2
    device = device_problems(rig)
    ok = not device
    if args.json:
        json.dump({"ok": ok, "file": rig.source, "line": None,
                   "problems": [{"field": d.split(":", 1)[0], "reason": d.split(":", 1)[-1].strip()} for d in device],
                   "warnings": list(rig.warnings), "summary": summary(rig)}, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0 if ok else 1
    s = summary(rig)
    print(f"{rig.source}: {'ok' if ok else 'INVALID'} - rig {rig.name!r}")
    t = s["tracker"]
    print(f"  tracker: UDP {t['port']}" + (f" multicast {t['multicast_group']}" if t["multicast_group"] else "")
          + f", {t['calibration']} calibration, glasses body {t['glasses_body_id']}")
    senders = t.get("accepted_senders")
    if senders is not None:
        print("  tracker data accepted from: " + ("any host (allowed_hosts = [\"any\"])" if senders == ["any"]
                                                  else ", ".join(senders) or "no host"))
    g = s["glasses"]
    print(f"  glasses: {g['markers']} markers (signature gap {g['signature_gap_mm']} mm), IPD {g['ipd_mm']:g} mm")
    print(f"  display: {s['display']['stereo']} at {s['display']['refresh_hz']:g} Hz")
    for sc in s["screens"]:
        print(f"  screen {sc['name']!r}: {sc['width_m']:g} x {sc['height_m']:g} m, {sc['pixels'][0]}x{sc['pixels'][1]} px, "
              f"{sc['presenter']} on output {sc['output']}, rest head {sc['rest_head_distance_m']:g} m in front")
    enabled = [n for n, on in s["devices"].items() if on]
    print(f"  devices: {', '.join(enabled) if enabled else 'none enabled'}")
    if s["cluster"]:
        c = s["cluster"]
        nodes = ", ".join(f"{n} -> {'+'.join(sc)}" for n, sc in c["nodes"].items())
        print(f"  cluster: master {c['master']} (PUB {c['state_port']}, ROUTER {c['control_port']}), "
              f"barrier {'on' if c['barrier'] else 'off'}, {'CURVE' if c['curve'] else 'no keys'}; nodes {nodes}")
    for w in rig.warnings:
        print(f"  warning: {w}")
    for d in device:
        print(f"  problem: {d}")
    return 0 if ok else 1


def run_list(args) -> int:
    """``rig list``: the shipped rig files with their descriptions; exit 0."""
    from vrfighter.rig.rigfile import load_rig, shipped_rigs

    names = shipped_rigs()
    if args.json:
        out = {}
        for n in names:
            r = load_rig(n)
            out[n] = {"file": r.source, "description": r.description}
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    for n in names:
        r = load_rig(n)
        print(f"{n:<10} {r.description}")
    return 0


def run_show(args) -> int:
    """``rig show``: the rig file as normalised TOML; exit 0, or 2 when it is invalid (one line per
    problem, each naming the file and field)."""
    from vrfighter.rig.rigfile import RigFileError, dump_rig, load_rig

    try:
        rig = load_rig(args.file)
    except RigFileError as err:
        print(str(err), file=sys.stderr)
        return 2
    sys.stdout.write(dump_rig(rig, header=f"vrfighter rig file (normalised from {rig.source})"))
    return 0
