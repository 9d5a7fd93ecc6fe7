"""Location of the packaged Hydra configs (never relative to the working directory)."""

from __future__ import annotations

from pathlib import Path

# conf/ sits at the repository root next to src/; an editable install finds it here.
CONFIG_DIR = Path(__file__).resolve().parents[3] / "conf"
