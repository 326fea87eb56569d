"""The procedural LiDAR street simulator: scenes, sensor models, ray casting, sequences."""
