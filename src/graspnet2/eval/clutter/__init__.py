"""Simulated clutter removal (paper VI.B, Table I; VGN's pile and packed benchmarks).

:mod:`.loop` plays the rounds (a round, its attempts, resumable per-round files, worker
processes), :mod:`.protocol` holds the protocols and the records of attempts and rounds, and
:mod:`.summary` their rates over rounds and seeds. Other packages import the names below from
here.
"""

from graspnet2.eval.clutter.loop import (
    draw_objects,
    load_object_pool,
    round_path,
    run_clutter,
    run_round,
    scene_state,
)
from graspnet2.eval.clutter.protocol import (
    AttemptRecord,
    ClutterProtocol,
    RoundRecord,
)
from graspnet2.eval.clutter.summary import ClutterSummary, summarize

__all__ = [
    "AttemptRecord",
    "ClutterProtocol",
    "ClutterSummary",
    "RoundRecord",
    "draw_objects",
    "load_object_pool",
    "round_path",
    "run_clutter",
    "run_round",
    "scene_state",
    "summarize",
]
