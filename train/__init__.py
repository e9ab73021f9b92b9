"""MAPPO / IPPO training with TorchRL."""
