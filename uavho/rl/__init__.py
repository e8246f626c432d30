"""Q-learning core: jitted kernels (``_kernels``), the training loop and the greedy rollout."""

from .train import (
                    DEFAULT,
                    PAPER,
                    AgentConfig,
                    LearningCurve,
                    Rollout,
                    TrainResult,
                    preset,
                    rollout,
                    train,
)

__all__ = ["AgentConfig", "DEFAULT", "PAPER", "preset", "train", "rollout", "TrainResult",
           "LearningCurve", "Rollout"]
