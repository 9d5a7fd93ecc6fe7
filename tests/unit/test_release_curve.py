"""scripts/release_curve.py: sessions joined by global step, checkpoints ranked by top-5."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.apps import load_script


@pytest.fixture(scope="module")
def curve():
    return load_script("release_curve")


def _run(
    root: Path, name: str, rows: list[str], ckpts: tuple[str, ...] = (), version: int = 0
) -> Path:
    run = root / name
    (run / "csv" / f"version_{version}").mkdir(parents=True)
    (run / "checkpoints").mkdir(exist_ok=True)
    (run / "config.yaml").write_text("data:\n  config:\n    batch_size: 4\n")
    header = "step,train/loss,val/top5_precision,val/top5_precision_by_confidence"
    metrics = run / "csv" / f"version_{version}" / "metrics.csv"
    metrics.write_text("\n".join([header, *rows]) + "\n")
    for c in ckpts:
        (run / "checkpoints" / c).write_bytes(b"")
    return run


def test_a_later_session_replaces_the_rows_of_its_steps(curve, tmp_path) -> None:
    first = _run(tmp_path, "a", ["49,0.9,,", "999,,0.5,0.6"], ("epoch000-step001000.ckpt",))
    # the next session resumed from step 500: its rows from there on are the ones that count
    second = _run(tmp_path, "b", ["999,,0.7,", "1999,,0.4,0.8"], ("epoch001-step002000.ckpt",))
    series, batch = curve.joined_rows([first, second])
    assert batch == 4
    assert series["val/top5_precision"] == {999: 0.7, 1999: 0.4}
    assert series["val/top5_precision_by_confidence"] == {999: 0.6, 1999: 0.8}  # kept where empty
    assert series["train/loss"] == {49: 0.9}
    ranked = curve.ranked_checkpoints([first, second], series["val/top5_precision"])
    assert [r["step"] for r in ranked] == [1000, 2000]  # by the top-5 logged before each save


def test_checkpoints_are_ranked_by_the_metric_the_run_monitored(curve, tmp_path) -> None:
    old = _run(tmp_path, "a", ["999,,0.5,0.6"])
    assert curve.monitored_metric([old]) == "val/top5_precision"  # a run of before the key
    new = _run(tmp_path, "b", ["1999,,0.4,0.8"])
    monitor = "val/top5_precision_by_confidence"
    (new / "config.yaml").write_text(
        "data:\n  config:\n    batch_size: 4\n"
        f"callbacks:\n  model_checkpoint:\n    monitor: {monitor}\n"
    )
    assert curve.monitored_metric([old, new]) == monitor  # the newest run's


def test_a_run_resumed_in_its_own_folder_joins_every_csv_version(curve, tmp_path) -> None:
    # ckpt_path=last continues in the run's folder and logs to the next csv/version_N
    run = _run(tmp_path, "a", ["999,,0.5,0.6", "1999,,0.55,"])
    for v in range(1, 11):  # version_10 must come after version_9, not after version_1
        # versions 2 and 10 trained step 1999 again: the newest one, 10, is the one that counts
        again = {2: ["1999,,0.9,"], 10: ["1999,,0.95,"]}.get(v, [])
        _run(tmp_path, "a", [*again, f"{1999 + v * 1000},,{v / 100},"], version=v)
    series, _ = curve.joined_rows([run])
    assert series["val/top5_precision"][999] == 0.5
    assert series["val/top5_precision"][1999] == 0.95
    assert series["val/top5_precision"][11999] == 0.1  # version_10's own row
    assert len(series["val/top5_precision"]) == 12


def test_compare_curves_puts_each_training_against_its_samples(tmp_path) -> None:
    compare = load_script("compare_curves")
    _run(tmp_path / "a", "r1", ["999,,0.5,0.6", "1999,0.4,0.55,0.7"])
    _run(tmp_path / "a", "r1", ["2999,,0.6,0.75"], version=1)  # resumed in its folder
    _run(tmp_path / "b", "r1", ["999,,0.2,0.3"])
    a = compare.training_curves(str(tmp_path / "a" / "*"))
    b = compare.training_curves(str(tmp_path / "b" / "*"))
    assert a["samples_seen"] == 12000 and b["samples_seen"] == 4000  # (step + 1) x batch 4
    assert a["curves"]["val/top5_precision"] == [[4000, 0.5], [8000, 0.55], [12000, 0.6]]
    assert "train/loss" not in a["curves"]  # validation series only
    compare.plot({"a": a, "b": b}, tmp_path / "pair.png")
    assert (tmp_path / "pair.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="no run"):
        compare.training_curves(str(tmp_path / "none" / "*"))
