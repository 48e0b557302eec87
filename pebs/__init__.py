"""pebs: pursuit-evasion with visibility constraints, belief states and self-play (TorchRL + Hydra)."""

__version__ = "0.1.0"
