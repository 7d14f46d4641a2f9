"""Where the data the project ships lives (static/: worlds, scenarios, CAN databases,
textures, arms, targets)."""

from pathlib import Path

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
