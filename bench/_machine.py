"""What every benchmark JSON records about the machine it ran on (shared machines are noisy)."""

from __future__ import annotations

import os
import platform
from typing import Any

import torch


def machine_info(load_before: tuple[float, float, float]) -> dict[str, Any]:
    """CPU count, versions, processor and the load average before and after the run."""
    return {
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
        "python": platform.python_version(),
        "processor": platform.processor() or platform.machine(),
        "loadavg_before": load_before,
        "loadavg_after": os.getloadavg(),
    }
