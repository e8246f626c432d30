"""Draw the figure of the README and the docs home page, ``docs/img/trajectories-80m.png``.

    python docs/make_figure.py

It runs a small sweep with uavho's own code — the default scenario at 80 m, the Prop. 1 weights,
Sh. Path, RSRP, Q-learning (default preset, seed 0) and the exact optimum — in a temporary folder,
and draws the report's trajectory figure (the paper's Fig. 4) at 150 dpi. The radio map comes
from the heatmap cache (``$UAVHO_CACHE_DIR``) or is built there first.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

TARGET = Path(__file__).resolve().parent / "img" / "trajectories-80m.png"


def main() -> int:
    from uavho.report import load_heatmaps, load_sweep, trajectories_figure
    from uavho.sweep import SweepConfig, run_sweep

    cfg = SweepConfig(altitudes_m=(80.0,), weights=((0.025, 0.9, 0.075),), seeds=(0,))
    with tempfile.TemporaryDirectory() as tmp:
        run_sweep(cfg, Path(tmp) / "sweep", jobs=1)
        sweep = load_sweep(Path(tmp) / "sweep")
        heatmap = load_heatmaps(sweep)[80.0]
        fig = trajectories_figure(sweep, heatmap, 80.0)
        TARGET.parent.mkdir(exist_ok=True)
        fig.savefig(TARGET, dpi=150, metadata={"Software": "uavho"})
    print(f"wrote {TARGET} ({TARGET.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
