"""Benchmark of a test target (`make test` by default) against a baseline revision, as CI runs it.

The host's speed drifts by up to 2x within minutes, so the two revisions are run alternately in
the same session and compared as medians and ratios. Every run gets a new git worktree of its
revision (HEAD for the current one, so commit first): no bytecode, as on a clean clone. In it
the revision's own ``make TARGET`` runs with the shared virtualenv, so each revision is timed
with its own test command (which tests, how many workers) and its own install step, which takes
the fast path when the dependencies are those the virtualenv was installed with.

A revision whose pyproject.toml differs from the one the virtualenv was installed from would
make its install step reinstall the package, pointing the shared virtualenv at a temporary
worktree; such a revision is refused before anything runs.

``--baseline-path DIR`` puts DIR first on the baseline's PYTHONPATH, for a package version the
baseline ran with (say an older pytest-xdist installed with ``pip install --target DIR``).
Writes outputs/bench/test_suite.json.

    python bench/test_suite.py [--baseline REV] [--target test] [--repeats 2] [--baseline-path DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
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


def _git(*args: str) -> bytes:
    return subprocess.run(["git", *args], cwd=REPO, capture_output=True, check=True).stdout


def _rev(name: str) -> str:
    return _git("rev-parse", "--short", name).decode().strip()


def _check_fast_install(rev: str, venv: Path) -> None:
    """Refuse ``rev`` unless its install step would skip pip: scripts/install.sh compares the
    sha256 of pyproject.toml and the torch constraint with the stamp of the last install."""
    stamp, constraints = venv / ".graspnet2-install-stamp", venv / "torch-constraint.txt"
    if not (stamp.is_file() and constraints.is_file()):
        raise SystemExit(f"{venv} has no install stamp: run `make install` first")
    digest = hashlib.sha256(_git("show", f"{rev}:pyproject.toml") + constraints.read_bytes())
    if digest.hexdigest() != stamp.read_text().strip():
        raise SystemExit(
            f"{rev}'s pyproject.toml is not the one {venv} was installed from: its install step "
            "would reinstall the package from a temporary worktree. Compare revisions with the "
            "same dependencies, or run `make install` at the current one first."
        )


def _run(rev: str, target: str, tmp: Path, env: dict[str, str], extra: Path | None) -> dict:
    """``make TARGET`` of ``rev`` in a new worktree (its install step, then its tests)."""
    with _worktree(rev, tmp / f"{rev}-{time.monotonic_ns()}") as worktree:
        run_env = {**env, "PYTHONPATH": _pythonpath(worktree, extra)}
        cmd = ["make", "--no-print-directory", target, f"VENV={env['VENV']}"]
        return _timed(cmd, worktree, run_env)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", default="HEAD~1", help="git revision to compare with")
    parser.add_argument("--target", default="test", help="the make target to time")
    parser.add_argument("--baseline-path", type=Path, default=None)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path, default=REPO / "outputs" / "bench" / "test_suite.json")
    args = parser.parse_args()
    venv = Path(sys.executable).parents[1]
    revs = {"current": _rev("HEAD"), "baseline": _rev(args.baseline)}
    for rev in revs.values():
        _check_fast_install(rev, venv)
    env = {**os.environ, "VENV": str(venv)}
    results: dict[str, list[dict[str, Any]]] = {"current": [], "baseline": []}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="graspnet2-bench-") as tmp:
        for repeat in range(args.repeats):
            # alternate which goes first: a drift of the host's speed hits both alike
            order = ["current", "baseline"] if repeat % 2 == 0 else ["baseline", "current"]
            for which in order:
                extra = args.baseline_path if which == "baseline" else None
                results[which].append(_run(revs[which], args.target, Path(tmp), env, extra))
                print(which, results[which][-1], flush=True)
    current, baseline = results["current"], results["baseline"]
    report = {
        "mode": f"make {args.target} of each revision in a new worktree (clean-clone bytecode)",
        "current_rev": revs["current"],
        "baseline_rev": revs["baseline"],
        "baseline_path": str(args.baseline_path) if args.baseline_path else None,
        "repeats": args.repeats,
        "runs": results,
        "median": {
            f"{which}_{key}": _median(runs, key)
            for which, runs in results.items()
            for key in ("wall_s", "cpu_s")
        },
        "max_wall_s": {which: max(r["wall_s"] for r in runs) for which, runs in results.items()},
        "ratio_wall_baseline_over_current": round(
            _median(baseline, "wall_s") / _median(current, "wall_s"), 2
        ),
        "ratio_cpu_baseline_over_current": round(
            _median(baseline, "cpu_s") / _median(current, "cpu_s"), 2
        ),
        "tests_passed": {w: _passed(results[w][-1]["summary"]) for w in ("current", "baseline")},
        "cpus": os.cpu_count(),
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2))
    print(json.dumps(report["median"], indent=2))
    print(f"baseline/current: make {args.target} x{report['ratio_wall_baseline_over_current']}, "
          f"CPU x{report['ratio_cpu_baseline_over_current']} -> {args.out}")  # fmt: skip


if __name__ == "__main__":
    main()
