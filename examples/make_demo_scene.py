"""Write the bundled demo scene (gftd_core/assets/demo_scene.json): a synthetic crossing.

Four walkers with hand-picked starts and velocities (not benchmark data):
two walking towards each other along x, one crossing along y, one slow
stroller. Run: ``python examples/make_demo_scene.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

DT, FRAMES = 0.4, 8
WALKERS = {  # id: (position at the current frame, velocity m/s, curvature rad/s)
    1: ((-1.5, 0.0), (1.3, 0.0), 0.0),
    2: ((1.6, 0.35), (-1.2, 0.0), 0.05),
    3: ((0.2, -2.0), (0.1, 1.1), -0.1),
    4: ((-2.5, 2.0), (0.4, -0.3), 0.0),
}


def history(current: tuple[float, float], velocity: tuple[float, float], turn: float) -> list[list[float]]:
    """Positions of the 8 observed frames ending at ``current``, oldest first."""
    pos, vel = np.array(current), np.array(velocity)
    points = [pos.copy()]
    for _ in range(FRAMES - 1):
        c, s = np.cos(-turn * DT), np.sin(-turn * DT)
        vel = np.array([c * vel[0] - s * vel[1], s * vel[0] + c * vel[1]])
        pos = pos - vel * DT
        points.append(pos.copy())
    return [[round(float(x), 3), round(float(y), 3)] for x, y in reversed(points)]


def main() -> None:
    agents = [{"id": i, "history": history(*spec)} for i, spec in WALKERS.items()]
    agents[0]["goal"] = [3.5, 1.0]
    out = Path(__file__).resolve().parents[1] / "gftd_core" / "assets" / "demo_scene.json"
    out.write_text(json.dumps({"description": "synthetic crossing scene made by gftd", "agents": agents}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
