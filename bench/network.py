"""Benchmark of the paper's PointNet++ network on the CPU.

Writes outputs/bench/network.json: forward latency at batch 1 and 8192 points in
``torch.inference_mode`` for the fast op path and the pure-torch reference, measured in the same
run and interleaved (so that load from other processes hits both alike); a per-stage and per-op
breakdown of both; the pre-projection ablation; training samples per second at batch 8 x 8192
(neighbourhoods + forward + backward + SGD step on a dummy loss) of the fast training path
(``train.samples_per_s``) and of the reference training path
(``train.reference_samples_per_s``), interleaved, with wall and CPU times, the phases, an op
profile and the data loading time per batch; parameter count and checkpoint size.

    python bench/network.py [--runs 20] [--threads 2,1] [--train-steps 7]

The input is a synthetic scene (spheres on a ground plane, graspnet2.data.synthetic) put through
the paper's preprocessing (centre, scale by M = 0.33, 8192 points), so that neighbourhoods have a
realistic density.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import time
import types
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from _machine import machine_info  # bench/_machine.py

from graspnet2 import runtime
from graspnet2.data.synthetic import random_scene_sample
from graspnet2.data.transforms import PreprocessConfig, preprocess
from graspnet2.nn import GraspNet, GraspNetConfig, count_parameters, train_ops
from graspnet2.nn import modules as nn_modules
from graspnet2.nn import pointnet2_ops as ops
from graspnet2.nn.neighbourhoods import NeighbourhoodPlan

REPO = Path(__file__).resolve().parents[1]
OPS = (
    "farthest_point_sample",
    "ball_query",
    "three_nn",
    "interpolation_weights",
    "group_points",
    "gather_points",
    "three_interpolate",
)


def scene_batch(batch: int, seed: int) -> torch.Tensor:
    clouds = []
    for b in range(batch):
        rng = np.random.default_rng(seed + b)
        sample = random_scene_sample(rng, num_points=8192, num_objects=5)
        clouds.append(preprocess(sample, PreprocessConfig(), rng, train=True).points)
    return torch.from_numpy(np.stack(clouds))


def stats_ms(times_s: list[float]) -> dict[str, float]:
    t = np.asarray(times_s) * 1e3
    return {
        "median_ms": float(np.median(t)),
        "p10_ms": float(np.percentile(t, 10)),
        "p90_ms": float(np.percentile(t, 90)),
        "min_ms": float(t.min()),
        "runs": len(t),
    }


@contextmanager
def preprojection(enabled: bool):
    """Switch the first-layer pre-projection of SA/FP stages off for the ablation."""
    sa, fp = nn_modules.SetAbstraction._preproject, nn_modules.FeaturePropagation._preproject
    if not enabled:
        nn_modules.SetAbstraction._preproject = lambda self, n: False
        nn_modules.FeaturePropagation._preproject = lambda self: False
    try:
        yield
    finally:
        nn_modules.SetAbstraction._preproject, nn_modules.FeaturePropagation._preproject = sa, fp


class StageTimer:
    """Wall time per backbone stage / head (forward hooks) and per op (wrapped functions)."""

    def __init__(self, net: GraspNet) -> None:
        self.totals: dict[str, float] = defaultdict(float)
        self._start: dict[str, float] = {}
        self._handles = []
        stages = {f"sa{i + 1}": m for i, m in enumerate(net.backbone.sa)}
        stages |= {f"fp{i + 1}": m for i, m in enumerate(net.backbone.fp)}
        stages["head"] = net.head
        for name, module in stages.items():
            self._handles.append(module.register_forward_pre_hook(self._pre(name)))
            self._handles.append(module.register_forward_hook(self._post(name)))
        # Replace the ops module seen by graspnet2.nn.modules (not the module itself), so that
        # ops calling ops (gather_points -> group_points) are not counted twice.
        wrapped = {name: self._wrap(name, getattr(ops, name)) for name in OPS}
        self._modules_ops = nn_modules.ops
        nn_modules.ops = types.SimpleNamespace(
            **{k: getattr(ops, k) for k in dir(ops) if not k.startswith("__")} | wrapped
        )

    def _pre(self, name):
        def hook(module, inputs):
            self._start[name] = time.perf_counter()

        return hook

    def _post(self, name):
        def hook(module, inputs, output):
            self.totals["stage/" + name] += time.perf_counter() - self._start[name]

        return hook

    def _wrap(self, name, fn):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            self.totals["op/" + name] += time.perf_counter() - t0
            return out

        return timed

    def close(self) -> None:
        for h in self._handles:
            h.remove()
        nn_modules.ops = self._modules_ops


def breakdown(net: GraspNet, x: torch.Tensor, impl: str, runs: int) -> dict[str, float]:
    timer = StageTimer(net)
    try:
        with ops.use_impl(impl), torch.inference_mode():
            net(x)
            timer.totals.clear()
            t0 = time.perf_counter()
            for _ in range(runs):
                net(x)
            total = time.perf_counter() - t0
    finally:
        timer.close()
    out = {k: v / runs * 1e3 for k, v in sorted(timer.totals.items())}
    out["total_with_hooks"] = total / runs * 1e3
    stages = sum(v for k, v in out.items() if k.startswith("stage/"))
    out["outside_stages"] = out["total_with_hooks"] - stages
    return out


def latency(net: GraspNet, x: torch.Tensor, runs: int, variants: dict) -> dict[str, dict]:
    """Interleaved timing of several variants (name -> context manager factory)."""
    times: dict[str, list[float]] = {name: [] for name in variants}
    with torch.inference_mode():
        for make in variants.values():  # warm-up
            for _ in range(3):
                with make():
                    net(x)
        for _ in range(runs):
            for name, make in variants.items():
                with make():
                    t0 = time.perf_counter()
                    net(x)
                    times[name].append(time.perf_counter() - t0)
    return {name: stats_ms(t) for name, t in times.items()}


def _dummy_loss(out) -> torch.Tensor:
    return (
        out.score.square().mean()
        + out.category_logits.square().mean()
        + (1 - out.normal[..., 2]).mean()
        + (1 - out.rotation_projected[..., 0] ** 2).mean()
    )


class TrainStep:
    """One SGD step of the paper network on a fixed batch, on the fast or the reference path.

    ``"reference"``: the first training code (index ops inside the forward pass,
    ``amax`` pooling, Bernoulli dropout, gathers) with glibc's default allocator.
    ``"fast"``: the default of train.py: the neighbourhood indices computed from the batch by
    the NeighbourhoodPlan (here in the timed step, in this process: in train.py the DataLoader
    workers do it), the fast training path and the allocator that keeps freed memory.
    ``"fast_given"``: the fast path with the indices computed beforehand (what the training
    process pays when the workers keep up).
    """

    def __init__(self, config: GraspNetConfig, batch: int, seed: int) -> None:
        torch.manual_seed(seed)
        self.net = GraspNet(config).train()
        self.opt = torch.optim.SGD(self.net.parameters(), lr=1e-4, momentum=0.9, weight_decay=2e-5)
        self.x = scene_batch(batch, seed)
        self.plan = self.net.neighbourhood_plan
        self.given = self.plan.batch(self.x)

    def __call__(self, variant: str, phases: dict[str, list[float]] | None = None) -> None:
        fast = variant != "reference"
        runtime.retain_freed_memory(fast)  # the reference runs with glibc's defaults
        marks = [time.perf_counter()]
        with train_ops.use_train_path("fast" if fast else "reference"):
            hood = None
            if variant == "fast":
                hood = self.plan.batch(self.x)
            elif variant == "fast_given":
                hood = self.given
            marks.append(time.perf_counter())
            loss = _dummy_loss(self.net(self.x, neighbourhoods=hood))
            marks.append(time.perf_counter())
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            marks.append(time.perf_counter())
            self.opt.step()
            marks.append(time.perf_counter())
        if phases is not None:
            for name, a, b in zip(PHASES, marks[:-1], marks[1:], strict=True):
                phases[name].append(b - a)


PHASES = ("neighbourhoods", "forward_and_loss", "backward", "optimizer")


def train_rates(config: GraspNetConfig, batch: int, steps: int, seed: int) -> dict:
    """Interleaved training steps of the fast path and the reference (same batch, same run)."""
    step = TrainStep(config, batch, seed)
    variants = ("reference", "fast", "fast_given")
    wall: dict[str, list[float]] = {v: [] for v in variants}
    cpu: dict[str, list[float]] = {v: [] for v in variants}
    phases = {v: {p: [] for p in PHASES} for v in variants}
    gemms, gemm_flop = step_gemms(step)
    gemm_wall: list[float] = []
    for v in variants:  # warm-up
        step(v)
    for _ in range(steps):
        for v in variants:
            t0, c0 = time.perf_counter(), time.process_time()
            step(v, phases[v])
            wall[v].append(time.perf_counter() - t0)
            cpu[v].append(time.process_time() - c0)
        t0 = time.perf_counter()
        for a, b in gemms:
            torch.mm(a, b)
        gemm_wall.append(time.perf_counter() - t0)
    runtime.retain_freed_memory(True)
    med = {v: float(np.median(wall[v])) for v in variants}
    med_cpu = {v: float(np.median(cpu[v])) for v in variants}
    out = {
        "batch": batch,
        "points": int(step.x.shape[1]),
        "steps": steps,
        "samples_per_s": batch / med["fast"],
        "reference_samples_per_s": batch / med["reference"],
        "speedup": med["reference"] / med["fast"],
        "samples_per_s_neighbourhoods_given": batch / med["fast_given"],
        "step_median_s": med["fast"],
        "reference_step_median_s": med["reference"],
        "step_cpu_median_s": med_cpu["fast"],
        "reference_step_cpu_median_s": med_cpu["reference"],
        "speedup_cpu_time": med_cpu["reference"] / med_cpu["fast"],
        # the dense matrix products of one fast step alone, back to back, in the same loop:
        # what no rewrite of the same float32 maths can go below
        "gemm_gflop_per_step": gemm_flop / 1e9,
        "gemm_only_step_median_s": float(np.median(gemm_wall)),
        "gemm_only_samples_per_s": batch / float(np.median(gemm_wall)),
        "max_speedup_at_zero_overhead": med["reference"] / float(np.median(gemm_wall)),
        "phases_median_ms": {
            v: {p: float(np.median(t)) * 1e3 for p, t in phases[v].items()} for v in variants
        },
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    out["ops_ms"] = {v: op_profile(step, v) for v in ("reference", "fast_given")}
    out["reference_index_ops_ms"] = reference_index_ops(step)
    return out


def step_gemms(step: TrainStep) -> tuple[list[tuple[torch.Tensor, torch.Tensor]], float]:
    """Operands of every dense matrix product of one fast training step (recorded shapes,
    random values) and their floating-point operations."""
    from torch.profiler import ProfilerActivity, profile

    csr = train_ops.three_interpolate
    train_ops.three_interpolate = ops.three_interpolate  # gathers: every mm left is dense
    try:
        with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
            step("fast_given")
    finally:
        train_ops.three_interpolate = csr
    pairs, flop = [], 0.0
    for e in prof.events():
        shapes = [tuple(s) for s in e.input_shapes if s]
        if e.name == "aten::mm" and len(shapes) >= 2:
            a, b = shapes[0], shapes[1]
        elif e.name == "aten::addmm" and len(shapes) >= 3:
            a, b = shapes[1], shapes[2]
        else:
            continue
        if len(a) != 2 or len(b) != 2 or a[1] != b[0]:
            continue
        pairs.append((torch.randn(*a), torch.randn(*b)))
        flop += 2.0 * a[0] * a[1] * b[1]
    return pairs, flop


#: torch profiler op names -> what the docs call them (the rest is "other").
OP_GROUPS = {
    "matmul (GEMM, sparse interpolation)": ("aten::mm", "aten::addmm", "aten::bmm"),
    "batch norm forward": ("aten::native_batch_norm",),
    "batch norm backward": ("aten::native_batch_norm_backward",),
    "ReLU forward and backward": (
        "aten::clamp_min_",
        "aten::clamp_min",
        "aten::threshold_backward",
    ),
    "max-pool forward and backward": (
        "aten::amax",
        "aten::max_pool2d_with_indices",
        "aten::eq",
        "aten::scatter_",
        "aten::sum",
    ),
    "gathers and scatters": (
        "aten::index_select",
        "aten::index_add_",
        "aten::scatter_add_",
        "aten::index",
    ),
    "dropout mask": ("aten::bernoulli_", "aten::random_", "aten::ge"),
    "elementwise (mul, copy, fill, ...)": (
        "aten::mul",
        "aten::mul_",
        "aten::copy_",
        "aten::fill_",
        "aten::add",
        "aten::add_",
        "aten::sub",
        "aten::div",
        "aten::addcmul_",
        "aten::div_",
        "aten::neg",
    ),
}


def op_profile(step: TrainStep, variant: str) -> dict[str, float]:
    """Self CPU time (ms, summed over threads' ops) of one step by op group (torch profiler)."""
    from torch.profiler import ProfilerActivity, profile

    step(variant)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step(variant)
    groups: dict[str, float] = defaultdict(float)
    lookup = {name: g for g, names in OP_GROUPS.items() for name in names}
    total = 0.0
    for e in prof.key_averages():
        if not e.key.startswith("aten::"):  # autograd and optimizer frames hold no own work
            continue
        ms = e.self_cpu_time_total / 1e3
        total += ms
        groups[lookup.get(e.key, "other")] += ms
    return {"total": total, **{k: v for k, v in sorted(groups.items(), key=lambda kv: -kv[1])}}


def reference_index_ops(step: TrainStep) -> dict[str, float]:
    """Time of the index ops inside one reference step (FPS, ball query, 3-NN), in ms."""
    names = ("farthest_point_sample", "ball_query", "three_nn")
    totals: dict[str, float] = defaultdict(float)
    original = nn_modules.ops
    wrapped = {}
    for name in names:
        fn = getattr(ops, name)

        def timed(*args, _fn=fn, _name=name, **kwargs):
            t0 = time.perf_counter()
            out = _fn(*args, **kwargs)
            totals[_name] += time.perf_counter() - t0
            return out

        wrapped[name] = timed
    nn_modules.ops = types.SimpleNamespace(
        **{k: getattr(ops, k) for k in dir(ops) if not k.startswith("__")} | wrapped
    )
    try:
        step("reference")
    finally:
        nn_modules.ops = original
    return {k: v * 1e3 for k, v in totals.items()}


def data_loading(config: GraspNetConfig, batch: int, batches: int) -> dict[str, float]:
    """Per-batch time of reading, preprocessing and collating synthetic scene shards in this
    process (num_workers 0), without and with the neighbourhood indices, in ms."""
    import tempfile

    from graspnet2.data.datamodule import SceneDataConfig, SceneDataModule
    from graspnet2.data.synthetic import write_synthetic_dataset

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        scenes = batch * batches // 2
        write_synthetic_dataset(
            tmp,
            scenes={"train": scenes, "val": 1, "test": 1},
            num_points=9000,
            scenes_per_shard=scenes,
        )
        for name, plan in (
            ("collate", None),
            ("collate_with_neighbourhoods", NeighbourhoodPlan(config.backbone)),
        ):
            dm = SceneDataModule(
                SceneDataConfig(root=Path(tmp), batch_size=batch, num_workers=0, shuffle_buffer=0),
                neighbourhoods=plan,
            )
            times = []
            t0 = time.perf_counter()
            for _ in dm.train_dataloader():
                times.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
            out[name] = float(np.median(times)) * 1e3
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--breakdown-runs", type=int, default=10)
    parser.add_argument(
        "--threads",
        type=lambda v: [int(t) for t in v.split(",")],
        default=[2, 1],
        help="torch thread counts to time inference at, comma-separated; the first is used "
        "for the breakdown and training",
    )
    parser.add_argument("--train-batch", type=int, default=8)
    parser.add_argument("--train-steps", type=int, default=7)
    parser.add_argument("--config", type=Path, default=REPO / "conf" / "model" / "paper.yaml")
    parser.add_argument("--out", type=Path, default=REPO / "outputs" / "bench" / "network.json")
    args = parser.parse_args()
    torch.set_num_threads(args.threads[0])
    load_before = os.getloadavg()

    config = GraspNetConfig.from_yaml(args.config)
    torch.manual_seed(0)
    net = GraspNet(config).eval()
    buf = io.BytesIO()
    torch.save(net.state_dict(), buf)
    x = scene_batch(1, seed=0)

    ref_runs = args.runs
    inference = {}
    for threads in args.threads:
        torch.set_num_threads(threads)
        timed = latency(
            net,
            x,
            ref_runs,
            {
                "fast": lambda: ops.use_impl("fast"),
                "fast_no_preprojection": lambda: _both(ops.use_impl("fast"), preprojection(False)),
                "torch_reference": lambda: ops.use_impl("torch"),
            },
        )
        timed["speedup_vs_reference"] = (
            timed["torch_reference"]["median_ms"] / timed["fast"]["median_ms"]
        )
        inference[f"threads_{threads}"] = timed
    torch.set_num_threads(args.threads[0])
    result = {
        "machine": {
            **machine_info(load_before),
            # OpenMP threads spin while waiting by default; on a shared, loaded machine that
            # made 2-thread runs up to 10x slower, and OMP_WAIT_POLICY=PASSIVE avoided it.
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "(unset)"),
        },
        "config": str(args.config),
        "parameters": count_parameters(net),
        "checkpoint_mb": buf.tell() / 1e6,
        "input": {"batch": 1, "points": int(x.shape[1]), "dtype": str(x.dtype)},
        "inference": inference,
        "breakdown_threads": args.threads[0],
        "breakdown_ms": {
            "fast": breakdown(net, x, "fast", args.breakdown_runs),
            "torch_reference": breakdown(net, x, "torch", max(2, args.breakdown_runs // 3)),
        },
    }
    result["train"] = train_rates(config, args.train_batch, args.train_steps, seed=1)
    result["train"]["data_loading_ms_per_batch"] = data_loading(config, args.train_batch, 3)
    result["machine"]["loadavg_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")

    print(f"params {result['parameters']:,}  checkpoint {result['checkpoint_mb']:.2f} MB")
    for key, timed in inference.items():
        print(
            f"forward b1 x 8192, {key} (median of {ref_runs}): "
            f"fast {timed['fast']['median_ms']:.1f} ms, "
            f"torch reference {timed['torch_reference']['median_ms']:.1f} ms "
            f"(x{timed['speedup_vs_reference']:.1f}), fast without pre-projection "
            f"{timed['fast_no_preprojection']['median_ms']:.1f} ms"
        )
    for impl, rows in result["breakdown_ms"].items():
        print(f"  {impl}: " + ", ".join(f"{k} {v:.1f}" for k, v in rows.items()))
    tr = result["train"]
    print(
        f"train batch {tr['batch']} x {tr['points']}: fast {tr['samples_per_s']:.2f} samples/s "
        f"({tr['step_median_s']:.2f} s/step), reference {tr['reference_samples_per_s']:.2f} "
        f"samples/s ({tr['reference_step_median_s']:.2f} s/step): x{tr['speedup']:.2f} "
        f"(CPU time x{tr['speedup_cpu_time']:.2f}); indices given: "
        f"{tr['samples_per_s_neighbourhoods_given']:.2f} samples/s; the step's "
        f"{tr['gemm_gflop_per_step']:.1f} GFLOP of GEMMs alone: "
        f"{tr['gemm_only_step_median_s']:.2f} s "
        f"(at most x{tr['max_speedup_at_zero_overhead']:.2f} over the reference)\n"
        f"  phases (ms): {json.dumps(tr['phases_median_ms'])}\n"
        f"  ops (ms): {json.dumps(tr['ops_ms'])}\n"
        f"  data loading (ms/batch): {tr['data_loading_ms_per_batch']}; peak RSS "
        f"{tr['peak_rss_mb']:.0f} MB\n"
        f"load average before {load_before}, after {result['machine']['loadavg_after']}\n"
        f"-> {args.out}"
    )


@contextmanager
def _both(a, b):
    with a, b:
        yield


if __name__ == "__main__":
    main()
