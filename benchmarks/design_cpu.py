"""CPU time of ``dbbcal design`` (the inverse kinematics of the candidate circles, the
paper's campaign, the validation poses and the programs take most of it), this checkout
against a baseline tree, with a check that both give the same bits.

Run: ``python3 benchmarks/design_cpu.py --baseline OTHER/src [--repeat 3]
[ROBOT ...]`` (default robots: the ur5e preset and examples/programs/abb-irb120.toml).

Per code tree (this checkout's ``src`` and ``--baseline``'s) one child process imports
dbbcal from that tree (``PYTHONPATH``); the parent has the children, in turn, design a
campaign for each robot with the defaults of ``dbbcal design``
(``dbbcal.workflow.campaign_design.plan_campaign``, then
``dbbcal.design.plan_folder.write_design``), ``--repeat`` times per robot and tree,
interleaved so that a change in the shared machine's load touches both trees alike.
CPU time is ``time.process_time`` of the child around the design and the writing of the
folder. Then one more job per tree, "ik battery": a fixed set of inverse-kinematics
solves on every preset (batches of tool poses from perturbed seeds, single poses,
position-only targets, a continuous path, targets out of reach with their diagnosis,
no joint limits, the multistart) and the joint Jacobians and forward kinematics of their
solutions.

Printed per job: the median CPU time of each tree, its lowest and highest, the ratio,
and whether the outputs are bit-identical. The design's fingerprint is the MD5 of every
file of the written folder (design.json without its ``timings_s``, the one thing that
holds a time) and of every array, number and string of the ``DesignResult`` (its
candidates' joints and observation rows, the programs, the prediction; without
``timings_s``); the battery's is that of every result's arrays (bytes) and reasons.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

from _paired_trees import ChildTree, code_trees, run_interleaved

HERE = Path(__file__).resolve().parent
DEFAULT_ROBOTS = ["ur5e", str(HERE.parent / "examples" / "programs" / "abb-irb120.toml")]
BATTERY = "ik-battery"


def _feed(h, value) -> None:
    """Everything of ``value`` into the hash ``h``: arrays by dtype, shape and bytes,
    floats by ``repr``, containers and dataclasses field by field (not the model, not
    ``timings_s``)."""
    import numpy as np

    if isinstance(value, np.ndarray):
        h.update(f"{value.dtype}{value.shape}".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            if f.name not in ("robot", "timings_s"):
                h.update(f.name.encode())
                _feed(h, getattr(value, f.name))
    elif isinstance(value, dict):
        for k in sorted(value, key=repr):
            h.update(repr(k).encode())
            _feed(h, value[k])
    elif isinstance(value, list | tuple):
        h.update(f"{type(value).__name__}{len(value)}".encode())
        for v in value:
            _feed(h, v)
    elif isinstance(value, np.generic):
        _feed(h, np.asarray(value))
    else:
        h.update(repr(value).encode())


def _folder_digest(folder: Path) -> str:
    h = hashlib.md5()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        h.update(str(path.relative_to(folder)).encode())
        if path.name == "design.json":
            doc = json.loads(path.read_text())
            doc.pop("timings_s", None)
            h.update(json.dumps(doc, sort_keys=True).encode())
        else:
            h.update(path.read_bytes())
    return h.hexdigest()


def _design(robot: str, work: Path, k: int) -> tuple[float, str]:
    from dbbcal.design.candidates import DesignOptions
    from dbbcal.design.plan_folder import write_design
    from dbbcal.workflow.campaign_design import plan_campaign

    out = work / f"design-{k}"
    t0 = time.process_time()
    plan = plan_campaign(robot, DesignOptions())
    write_design(plan.result, out, force=True)
    cpu = time.process_time() - t0
    h = hashlib.md5(_folder_digest(out).encode())
    _feed(h, plan.result)
    return cpu, h.hexdigest()


def _battery_results(model, rng):
    """The battery's solves on one model (see the module docstring), as a list."""
    import numpy as np

    from dbbcal.campaign import circle_joints
    from dbbcal.kinematics.ik import ik_multistart, solve_ik_detailed
    from dbbcal.kinematics.jacobian import joint_jacobian

    n = model.n_joints
    lo = np.where(np.isfinite(model.limits[:, 0]), model.limits[:, 0], -np.pi)
    hi = np.where(np.isfinite(model.limits[:, 1]), model.limits[:, 1], np.pi)
    q_true = rng.uniform(np.maximum(lo, -np.pi) * 0.8, np.minimum(hi, np.pi) * 0.8, (40, n))
    poses = model.fk(q_true)
    seeds = q_true + rng.normal(0.0, 0.3, q_true.shape)
    far = poses[:3].copy()
    far[:, :3, 3] *= 10.0
    out = [solve_ik_detailed(model, poses, seeds),
           solve_ik_detailed(model, poses[:7], seeds[0], restarts=0),
           solve_ik_detailed(model, poses[:, :3, 3], seeds, position_only=True),
           solve_ik_detailed(model, poses, seeds, respect_limits=False, diagnose=False),
           solve_ik_detailed(model, np.concatenate([far, poses[:5]]), seeds[:8])]
    out += [solve_ik_detailed(model, poses[i], seeds[i]) for i in range(6)]
    centre = model.fk_positions(q_true[0])
    arc = np.radians(np.arange(0.0, 360.0, 6.0))
    for path in (False, True):
        try:
            out.append(model.ik(model.fk(circle_joints(model, centre, 80.0, arc, [np.pi, 0, 0],
                                                       seed_rad=q_true[0])), q_true[0],
                                path=path))
        except (ValueError, ArithmeticError) as exc:    # out of reach on this robot
            out.append(str(exc))
    try:
        out.append(ik_multistart(model, poses[0], n_starts=24, seed=3))
    except ArithmeticError as exc:
        out.append(str(exc))
    out.append(joint_jacobian(model, out[0].q))
    out.append(model.fk(out[0].q))
    return out


def _battery() -> tuple[float, str]:
    import numpy as np

    import dbbcal

    h = hashlib.md5()
    t0 = time.process_time()
    for name in dbbcal.list_presets():
        model = dbbcal.load_robot(name)
        h.update(name.encode())
        _feed(h, _battery_results(model, np.random.default_rng(20261224)))
    return time.process_time() - t0, h.hexdigest()


def _child(jobs: list[str]) -> None:
    """For each index read from stdin, run that job; print its CPU time (s) and its
    fingerprint."""
    warnings.simplefilter("ignore")
    protocol, sys.stdout = sys.stdout, sys.stderr     # anything else printed goes aside
    import dbbcal  # noqa: F401  (the import's CPU is not the design's)

    print("ready", file=protocol, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for line in sys.stdin:
            k = int(line)
            cpu, digest = _battery() if jobs[k] == BATTERY else _design(jobs[k], Path(tmp), k)
            print(cpu, digest, file=protocol, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("robots", nargs="*", default=DEFAULT_ROBOTS,
                    help="preset names or robot TOML files")
    ap.add_argument("--baseline", type=Path, help="src folder of the code to compare with")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-battery", action="store_true", help="skip the IK battery")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    jobs = [r if Path(r).suffix != ".toml" else str(Path(r).resolve()) for r in args.robots]
    if not args.no_battery:
        jobs.append(BATTERY)
    if args.child:
        _child(jobs)
        return
    srcs = code_trees(args.baseline)
    cpu: dict[tuple[str, int], list[float]] = {}
    prints: dict[tuple[str, int], set[str]] = {}

    def record(name: str, k: int, answer: str) -> None:
        t, digest = answer.split()
        cpu.setdefault((name, k), []).append(float(t))
        prints.setdefault((name, k), set()).add(digest)

    with tempfile.TemporaryDirectory() as tmp:
        trees = {name: ChildTree(__file__, src, [*args.robots, *(
            ["--no-battery"] if args.no_battery else [])], Path(tmp))
            for name, src in srcs.items()}
        run_interleaved(trees, len(jobs), args.repeat, record)
    for k, job in enumerate(jobs):
        print(f"{Path(job).name if job != BATTERY else BATTERY}")
        med = {}
        for name in trees:
            t = cpu[name, k]
            med[name] = statistics.median(t)
            print(f"  {name:9s} CPU median {med[name]:6.2f} s (min {min(t):.2f}, "
                  f"max {max(t):.2f}, {len(t)} runs)")
            if len(prints[name, k]) != 1:
                print(f"  {name}: the outputs differ between repeats")
        if "baseline" in trees:
            same = prints["this", k] == prints["baseline", k]
            print(f"  this / baseline {med['this'] / med['baseline']:.3f}; outputs "
                  + ("bit-identical" if same else "DIFFER"))


if __name__ == "__main__":
    main()
