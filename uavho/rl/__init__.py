"""Q-learning core: jitted kernels (``_kernels``), the training loop and the greedy rollout."""

from .train import (
                    DEFAULT,
                    PAPER,
                    AgentConfig,
                    LearningCurve,
                    Rollout,
                    TrainResult,
                    episode_cap,
                    least_w_en,
                    preset,
                    proves_optimality,
                    rollout,
                    train,
)

# (``uavho.rl.train`` is the function: the module's other names are exported here too)
__all__ = ["AgentConfig", "DEFAULT", "PAPER", "preset", "train", "rollout", "TrainResult",
           "LearningCurve", "Rollout", "proves_optimality", "episode_cap", "least_w_en"]
