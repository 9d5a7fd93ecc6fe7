"""Benchmark of the README's test command (`make test`) against a baseline revision.

The host's speed drifts by up to 2x within minutes, so the two are run alternately in the same
session and compared as medians and ratios. Each repeat runs, for the working tree and for the
baseline revision (checked out in a temporary git worktree, removed afterwards):

- the default suite, ``python -m pytest -q -n 2`` as ``make test`` runs it, with the same
  virtualenv; wall time and the CPU seconds of the whole process tree;
- for the working tree also the install step (``scripts/install.sh``), which ``make test``
  runs first. The baseline's own install step is not run: it would reinstall the package
  from the baseline's worktree into the shared virtualenv.

``--baseline-path DIR`` puts DIR first on the baseline's PYTHONPATH, for a package version the
baseline ran with (say an older pytest-xdist installed with ``pip install --target DIR``).

``--fresh`` measures what CI measures on a clean clone: every run, of the current commit (HEAD,
so commit first) and of the baseline alike, gets a new worktree without any bytecode, and its
own ``scripts/install.sh`` (the fast path: the virtualenv is shared) runs before pytest, as
``make test`` does after ``.ci/run``'s ``make lint`` installed everything. Their sum is the
``make test`` time. Writes outputs/bench/test_suite.json (test_suite_fresh.json with --fresh).

    python bench/test_suite.py [--baseline REV] [--baseline-path DIR] [--repeats 2] [--fresh]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def _timed(cmd: list[str], cwd: Path, env: dict[str, str]) -> dict[str, Any]:
    """Wall seconds, CPU seconds of the process tree and the pytest summary of one run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    summary = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed in {cwd}:\n{proc.stdout[-3000:]}")
    return {"wall_s": round(wall, 2), "cpu_s": round(cpu, 1), "summary": summary}


def _passed(summary: str) -> int:
    match = re.search(r"(\d+) passed", summary)
    return int(match.group(1)) if match else 0


def _median(runs: list[dict[str, Any]], key: str) -> float:
    return round(statistics.median(r[key] for r in runs), 2)


def _comparison(
    results: dict[str, list[dict[str, Any]]], wall_key: str, load_before: tuple[float, ...]
) -> dict[str, Any]:
    """The ratios of the medians (baseline over current), the tests passed, the host's load."""
    current, baseline = results["current"], results["baseline"]
    return {
        "ratio_wall_baseline_over_current": round(
            _median(baseline, wall_key) / _median(current, wall_key), 2
        ),
        "ratio_cpu_baseline_over_current": round(
            _median(baseline, "cpu_s") / _median(current, "cpu_s"), 2
        ),
        "tests_passed": {w: _passed(results[w][-1]["summary"]) for w in ("current", "baseline")},
        "cpus": os.cpu_count(),
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
    }


def _write(report: dict[str, Any], out: Path, what: str) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(json.dumps(report["median"], indent=2))
    print(f"baseline/current: {what} x{report['ratio_wall_baseline_over_current']}, "
          f"CPU x{report['ratio_cpu_baseline_over_current']} -> {out}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="HEAD~1", help="git revision to compare with")
    parser.add_argument("--baseline-path", type=Path, default=None)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--fresh", action="store_true", help="new worktrees, as on a clean clone")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if args.out is None:
        name = "test_suite_fresh.json" if args.fresh else "test_suite.json"
        args.out = REPO / "outputs" / "bench" / name
    if args.fresh:
        return _main_fresh(args)
    rev = _rev(args.baseline)
    python = sys.executable
    pytest_cmd = [python, "-m", "pytest", "-q", "-n", "2", "-p", "no:cacheprovider"]
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    current_env = {**env, "PYTHONPATH": str(REPO / "src")}
    results: dict[str, list[dict[str, Any]]] = {"current": [], "baseline": [], "install": []}
    load_before = os.getloadavg()
    with (
        tempfile.TemporaryDirectory(prefix="graspnet2-bench-") as tmp,
        _worktree(rev, Path(tmp) / "baseline") as worktree,
    ):
        baseline_env = {**env, "PYTHONPATH": _pythonpath(worktree, args.baseline_path)}
        for repeat in range(args.repeats):
            # alternate which goes first: a drift of the host's speed hits both alike
            order = ["current", "baseline"] if repeat % 2 == 0 else ["baseline", "current"]
            for which in order:
                if which == "current":
                    venv = {**current_env, "VENV": str(Path(python).parents[1])}
                    install = ["bash", "scripts/install.sh"]
                    results["install"].append(_timed(install, REPO, venv))
                    results["current"].append(_timed(pytest_cmd, REPO, current_env))
                else:
                    results["baseline"].append(_timed(pytest_cmd, worktree, baseline_env))
                print(which, results[which][-1], flush=True)
    current, baseline = results["current"], results["baseline"]
    report = {
        "baseline_rev": rev,
        "baseline_path": str(args.baseline_path) if args.baseline_path else None,
        "repeats": args.repeats,
        "runs": results,
        "median": {
            "current_pytest_wall_s": _median(current, "wall_s"),
            "baseline_pytest_wall_s": _median(baseline, "wall_s"),
            "current_pytest_cpu_s": _median(current, "cpu_s"),
            "baseline_pytest_cpu_s": _median(baseline, "cpu_s"),
            "current_install_wall_s": _median(results["install"], "wall_s"),
            "current_make_test_wall_s": round(
                _median(current, "wall_s") + _median(results["install"], "wall_s"), 1
            ),
        },
        **_comparison(results, "wall_s", load_before),
    }
    _write(report, args.out, "pytest wall")


@contextlib.contextmanager
def _worktree(rev: str, path: Path) -> Iterator[Path]:
    """``rev`` checked out at ``path`` (a git worktree, no bytecode), removed afterwards."""
    subprocess.run(
        ["git", "worktree", "add", "--detach", "-q", str(path), rev], cwd=REPO, check=True
    )
    try:
        yield path
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(path)], cwd=REPO)


def _pythonpath(worktree: Path, first: Path | None) -> str:
    """PYTHONPATH that imports the worktree's package, after ``first`` (say an older
    pytest-xdist for the baseline) where given."""
    paths = [str(worktree / "src")]
    if first is not None:
        paths.insert(0, str(first.resolve()))
    return os.pathsep.join(paths)


def _rev(name: str) -> str:
    return subprocess.run(
        ["git", "rev-parse", "--short", name], cwd=REPO, capture_output=True, text=True,
        check=True,
    ).stdout.strip()  # fmt: skip


def _fresh_run(rev: str, tmp: Path, env: dict[str, str], extra_path: Path | None) -> dict[str, Any]:
    """`make test` of ``rev`` in a new worktree: its install step, then pytest; both timed."""
    with _worktree(rev, tmp / f"{rev}-{time.monotonic_ns()}") as worktree:
        run_env = {**env, "PYTHONPATH": _pythonpath(worktree, extra_path)}
        install = _timed(["bash", "scripts/install.sh"], worktree, run_env)
        pytest_cmd = [sys.executable, "-m", "pytest", "-q", "-n", "2", "-p", "no:cacheprovider"]
        result = _timed(pytest_cmd, worktree, run_env)
    result["install_wall_s"] = install["wall_s"]
    result["make_test_wall_s"] = round(install["wall_s"] + result["wall_s"], 2)
    return result


def _main_fresh(args: argparse.Namespace) -> None:
    current_rev, baseline_rev = _rev("HEAD"), _rev(args.baseline)
    venv = str(Path(sys.executable).parents[1])
    env = {**os.environ, "PYTHONHASHSEED": "0", "VENV": venv}
    results: dict[str, list[dict[str, Any]]] = {"current": [], "baseline": []}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="graspnet2-bench-") as tmp:
        for repeat in range(args.repeats):
            order = ["current", "baseline"] if repeat % 2 == 0 else ["baseline", "current"]
            for which in order:
                rev = current_rev if which == "current" else baseline_rev
                extra = args.baseline_path if which == "baseline" else None
                results[which].append(_fresh_run(rev, Path(tmp), env, extra))
                print(which, results[which][-1], flush=True)
    report = {
        "mode": "fresh worktrees (clean-clone bytecode), install step + pytest -n 2",
        "current_rev": current_rev,
        "baseline_rev": baseline_rev,
        "baseline_path": str(args.baseline_path) if args.baseline_path else None,
        "repeats": args.repeats,
        "runs": results,
        "median": {
            f"{which}_{key}": _median(runs, key)
            for which, runs in results.items()
            for key in ("make_test_wall_s", "wall_s", "cpu_s")
        },
        "max_make_test_wall_s": {
            w: max(r["make_test_wall_s"] for r in runs) for w, runs in results.items()
        },  # fmt: skip
        **_comparison(results, "make_test_wall_s", load_before),
    }
    _write(report, args.out, "make test")


if __name__ == "__main__":
    main()
