"""A large but feasible world (issue 7): J = 600 (6 km at 10 m) and 128 cells. Run as a script, it
builds one altitude and trains on it and prints the peak memory and times as JSON."""

from __future__ import annotations

import json
import sys
import time


def large_scenario_dict() -> dict:
    from uavho.radio.layout import hex_layout
    pos, rng = hex_layout(43, 6000.0, 985.0, 0.15, 43)
    sites = []
    for s, (x, y) in enumerate(pos):
        rot = float(rng.uniform(0, 120))
        az = [rot, rot + 180.0] if s == 0 else [rot, rot + 120.0, rot + 240.0]
        sites.append({"name": f"L{s}", "x_m": float(x), "y_m": float(y), "height_m": 25.0,
                      "azimuths_deg": az})
    return {"scenario": {"name": "large", "area_m": 6000.0, "step_m": 10.0,
                         "warehouse_m": [500.0, 700.0], "dropoff_m": [5400.0, 5100.0]},
            "radio": {"tx_power_dbm": 27.0, "antenna": {"tilt_deg": 8.0}},
            "city": {"environment": "urban", "seed": 3, "resolution_m": 5.0},
            "sites": sites}


def main() -> None:
    from uavho.config import Weights, scenario_from_dict
    from uavho.mission import mission_from_heatmap
    from uavho.radio import build_heatmap
    from uavho.resources import peak_rss_bytes
    from uavho.rl.train import preset, train

    sc = scenario_from_dict(large_scenario_dict())
    base = peak_rss_bytes()
    t0 = time.perf_counter()
    hm = build_heatmap(sc, 80.0)
    t_build = time.perf_counter() - t0
    after_build = peak_rss_bytes()
    m = mission_from_heatmap(hm, sc, top_k_cells=3, weights=Weights(0.025, 0.9, 0.075))
    del hm
    t0 = time.perf_counter()
    res = train(m, preset("default").replace(episodes=int(sys.argv[1]) if len(sys.argv) > 1
                                             else 3000), seed=0)
    t_train = time.perf_counter() - t0
    peak = peak_rss_bytes()
    print(json.dumps({"grid": sc.grid_size, "cells": sc.n_cells,
                      "tensor_bytes": 600 * 600 * 128 * 4,
                      "build_s": t_build, "train_s": t_train, "steps": res.total_steps,
                      "build_peak_increment": after_build - base, "peak_increment": peak - base,
                      "status": res.greedy.status}))


if __name__ == "__main__":
    sys.path.insert(0, __file__.rsplit("/", 1)[0])
    main()
