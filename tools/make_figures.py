"""The figures and numbers the README and the docs show, made from a real run: ``python tools/make_figures.py``.

Runs the main job (``magtwin rehearse``, the default experiment) into a temporary folder, copies its figures to
``docs/figures/``, writes ``docs/figures/rehearsal.json`` (the command, its headline numbers and its time) and
``docs/figures/rehearsal.md`` (the same as a table, which the tutorial includes), and rewrites the README's
numbers between its ``<!-- numbers -->`` markers. With ``--suite`` it also times the test suite, whole and the
quick loop (``-m "not slow"``). ``tests/test_rehearse.py`` fails when a fresh rehearsal's numbers drift from
these.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))
FIGURES = ROOT / "docs" / "figures"
COMMAND = "magtwin rehearse --out rehearsal"
MARK_START, MARK_END = "<!-- numbers: tools/make_figures.py writes this block -->", "<!-- end of numbers -->"


def readme_block(record: dict) -> str:
    """The README's numbers, from ``rehearsal.json``'s record."""
    from magtwin.workflows.report import headline_markdown

    t = record["seconds"]
    timing = f"`{record['command']}` took {t['rehearse']:.0f} s on 2 cores"
    if "suite" in t:
        timing += (f"; the tests take {t['suite'] / 60:.0f} min, the quick loop (`-m \"not slow\"`) "
                   f"{t['quick'] / 60:.0f} min")
    lines = [MARK_START, "", timing + ". What it measured:", "", headline_markdown(record["headline"]).rstrip(), "",
             MARK_END]
    return "\n".join(lines)


def replace_block(text: str, block: str) -> str:
    start, end = text.index(MARK_START), text.index(MARK_END) + len(MARK_END)
    return text[:start] + block + text[end:]


def _timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True)
    return time.perf_counter() - t0


def _write(record: dict) -> None:
    """rehearsal.json, rehearsal.md, the README's numbers block and every docs block (``tools/doc_numbers.py``)
    from ``record`` and the other records under docs/figures."""
    from doc_numbers import records, rewrite

    from magtwin.workflows.report import headline_markdown

    (FIGURES / "rehearsal.json").write_text(json.dumps(record, indent=2) + "\n")
    (FIGURES / "rehearsal.md").write_text(headline_markdown(record["headline"]))
    readme = ROOT / "README.md"
    readme.write_text(replace_block(readme.read_text(), readme_block(record)))
    rewrite(records())


def _speed_ref() -> float:
    """The machine's speed figure (ms per 1000 iterations of ``speed_ref.py``'s fixed workload, 33 on the machine
    the compute goals are stated for), measured here with the same workload."""
    import numpy as np

    def work(n=1000):
        rng, acc, R = np.random.default_rng(0), 0.0, np.eye(3)
        for _ in range(n):
            v = rng.standard_normal(3)
            a = np.arctan2(v[1], v[0])
            c, s_ = np.cos(a), np.sin(a)
            R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ R
            acc += float(np.linalg.norm(np.clip(np.linalg.solve(R + 2 * np.eye(3), v), -1, 1)))
        return acc

    work(200)
    best = float("inf")
    for _ in range(7):
        t0 = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - t0)
    return round(best * 1e3, 2)


BUDGET_CASES = (("free", 1), ("free", 16), ("confocal", 16))  # (scene, Hall samples) at 5 mT, 10 deg, 30 benches


def measure_budget() -> dict:
    """docs/figures/budget.json: ``magtwin budget --field-mT 5 --step-deg 10 --runs 30`` (seed 0) per case."""
    from magtwin.jobs.calibration import budget
    from twin.bench.setup import Setup

    cases = {}
    for scene, samples in BUDGET_CASES:
        t0 = time.perf_counter()
        summary = budget(Setup(scene=scene), field_T=5e-3, step_deg=10.0, runs=30, hall_samples=samples).summary
        cases[f"{scene}_{samples}"] = {"summary": summary, "seconds": time.perf_counter() - t0}
    return {"command": "magtwin budget --scene SCENE --field-mT 5 --step-deg 10 --runs 30 --hall-samples N",
            "cases": cases, "speed_ref": _speed_ref()}


PLACEMENT_CASE = dict(scene="confocal", fields_T=(20e-3,), sphere="full", step_deg=15.0)


def measure_placement() -> dict:
    """docs/figures/placement.json: the setup search of docs/placement.md section 6 (seed 0, two workers)."""
    from magtwin.jobs.place import place
    from twin.bench.setup import Setup

    speed_before = _speed_ref()
    t0 = time.perf_counter()
    summary = place(Setup(scene=PLACEMENT_CASE["scene"]), fields_T=PLACEMENT_CASE["fields_T"],
                    sphere=PLACEMENT_CASE["sphere"], step_deg=PLACEMENT_CASE["step_deg"], workers=2).summary
    return {"command": "magtwin place --scene confocal --field-mT 20 --sphere full --step-deg 15 --workers 2",
            "summary": summary, "seconds": time.perf_counter() - t0,
            "speed_ref": round((speed_before + _speed_ref()) / 2, 2)}


def measure_bench() -> dict:
    """docs/figures/bench.json: tools/bench.py's ik_success, plan_time and motion, as docs/ik.md and
    docs/planning.md quote them."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench", ROOT / "tools" / "bench.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return {"ik_success": bench.ik_success(), "plan_time": bench.plan_time(), "motion": bench.motion(),
            "scene_build": _scene_build_seconds(), "speed_ref": _speed_ref()}


def _scene_build_seconds() -> dict:
    """``magtwin scene build assets/scenes/confocal.toml`` with an empty cache, then again with the cache filled."""
    import os

    from twin.core.assets import asset
    from twin.model.scene_build import build_scene

    old = os.environ.get("MAGTWIN_HOME")
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MAGTWIN_HOME"] = str(Path(tmp) / "home")
        try:
            for key, folder in (("cold_s", "first"), ("cached_s", "second")):
                t0 = time.perf_counter()
                build_scene(asset("scenes", "confocal.toml"), Path(tmp) / folder)
                out[key] = time.perf_counter() - t0
        finally:
            if old is None:
                os.environ.pop("MAGTWIN_HOME", None)
            else:
                os.environ["MAGTWIN_HOME"] = old
    return out


def measure_track() -> dict:
    """docs/figures/track.json: tools/bench.py's track (the tracker and its baselines, 600 s simulated, three
    cases), as docs/nv.md section 7 quotes it."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench", ROOT / "tools" / "bench.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return {"command": "magtwin track --scene SCENE --diffusion-deg2-per-s D --duration-s 600", "track": bench.track(),
            "speed_ref": _speed_ref()}


def measure_session() -> dict:
    """docs/figures/session.json: ``magtwin session assets/sessions/confocal_5_sites.toml``, as docs/nv.md
    section 8 quotes it."""
    from magtwin.jobs.rehearse import session as session_job
    from twin.core.assets import asset

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = session_job(asset("sessions", "confocal_5_sites.toml"), Path(tmp) / "session").summary
    return {"command": "magtwin session assets/sessions/confocal_5_sites.toml", "summary": summary,
            "seconds": time.perf_counter() - t0, "speed_ref": _speed_ref()}


MEASURED = {"budget": measure_budget, "placement": measure_placement, "bench": measure_bench, "track": measure_track,
            "session": measure_session}


def main(argv=None) -> int:
    import os

    # a fresh $MAGTWIN_HOME, as the test that checks these numbers has: the planner's roadmap learns from every
    # query it answers, so a used one plans other paths
    home = tempfile.mkdtemp(prefix="magtwin-figures-home-")
    os.environ["MAGTWIN_HOME"] = home
    try:
        return _make(argv)
    finally:
        shutil.rmtree(home, ignore_errors=True)


def _make(argv) -> int:
    from magtwin.workflows.rehearsal import rehearse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", action="store_true", help="also time the whole test suite and the quick loop")
    p.add_argument("--suite-seconds", nargs=2, type=float, metavar=("FULL", "QUICK"),
                   help="record suite times measured elsewhere (the pytest lines of a .ci/run) instead")
    for name, fn in MEASURED.items():
        p.add_argument(f"--{name}", action="store_true", help=f"also measure {fn.__doc__.split(':')[0]}")
    args = p.parse_args(argv)
    for name, fn in MEASURED.items():
        if getattr(args, name):
            (FIGURES / f"{name}.json").write_text(json.dumps(fn(), indent=1, default=float) + "\n")
    if args.suite_seconds and not all(0 < t < 86_400 for t in args.suite_seconds):
        p.error("--suite-seconds takes two durations in seconds, each in (0, 86400)")
    previous = json.loads((FIGURES / "rehearsal.json").read_text()) if (FIGURES / "rehearsal.json").exists() else {}
    seconds = {k: v for k, v in previous.get("seconds", {}).items() if k in ("suite", "quick", "install")}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        r = rehearse(out=Path(tmp) / "rehearsal", progress=False)
        seconds["rehearse"] = time.perf_counter() - t0
        for name in ("calibration.png", "design.png", "nv.png"):
            shutil.copy(Path(tmp) / "rehearsal" / name, FIGURES / name)
    from magtwin.workflows.report import headline

    if args.suite_seconds:
        seconds["suite"], seconds["quick"] = args.suite_seconds
    record = {"command": COMMAND, "headline": headline(r.summary()), "seconds": seconds}
    _write(record)  # before the suite, whose rehearsal test compares a fresh run with these numbers
    if args.suite:
        seconds["suite"] = _timed([sys.executable, "-m", "pytest", "-q"])
        seconds["quick"] = _timed([sys.executable, "-m", "pytest", "-q", "-m", "not slow"])
        _write(record)
    print(json.dumps(record, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
