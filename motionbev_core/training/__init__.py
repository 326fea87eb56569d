"""Training of MotionBEV models (``motionbev train CONFIG.yaml``); see ``loop`` and ``config``."""

from .config import TrainConfig, load_train_config, train_config_from_dict
from .loop import TrainSummary, run_training, train

__all__ = ["TrainConfig", "TrainSummary", "load_train_config", "run_training",
           "train", "train_config_from_dict"]
