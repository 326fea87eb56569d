"""Training of MotionBEV models (``motionbev train CONFIG.yaml``); see ``loop`` and ``config``."""

from motionbev_core.training.config import TrainConfig, load_train_config, train_config_from_dict
from motionbev_core.training.loop import TrainSummary, run_training, train

__all__ = ["TrainConfig", "TrainSummary", "load_train_config", "run_training",
           "train", "train_config_from_dict"]
