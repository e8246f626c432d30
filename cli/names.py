"""The library's setting names and the CLI options that set them, in a module that imports
nothing: the command group renders error messages with it without loading NumPy or the
library's modules (``uavho --help`` stays light)."""

#: The library's setting names and the options that set them (for error messages).
OPTION_OF = {
    "altitude_m": "--h", "altitudes_m": "--altitudes", "threshold_dbm": "--threshold",
    "thresholds_dbm": "--thresholds", "top_k": "--top-k", "los_mode": "--los",
    "start_m": "--start", "goal_m": "--goal", "epsilon_min": "--epsilon-min",
    "epsilon_decay": "--epsilon-decay", "max_steps": "--max-steps", "q_init": "--q-init",
    "algorithm": "--algorithm", "algorithms": "--algorithms", "preset": "--preset",
    "presets": "--presets", "episodes": "--episodes", "seed": "--seed", "seeds": "--seeds",
    "alpha": "--alpha", "replay": "--replay", "discount": "--discount", "epsilon": "--epsilon",
    "state": "--state", "association": "--association", "associations": "--associations",
    "weights": "--weights", "jobs": "--jobs", "heatmap_file": "--heatmap",
    "fc_hz": "--fc-hz", "step_m": "--step", "origin_m": "--origin", "dataset": "--dataset",
    "cells": "--cells", "cache_dir": "--cache-dir", "layers_m": "--layers",
    "start_h": "--start-h", "goal_h": "--goal-h", "min_separation_m": "--min-separation",
    "name": "--name",
}

#: what the parsers of whole numbers (uavho.cli.options.count, .seed) raise: the command group
#: words it with the option's name and the value given
NOT_A_COUNT = "uavho: not a count"
NOT_A_SEED = "uavho: not a seed"
FAR_TOO_LARGE = "uavho: far too large"
