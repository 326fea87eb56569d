"""The learned half: network (network.py), architectures (arch.py), authors' checkpoint import
(checkpoint.py), TorchScript model files (modelfile.py), BatchNorm folding (fold.py)."""
