"""The two monitors' networks (plain ``nn.Module`` classes with dataclass configs)."""
