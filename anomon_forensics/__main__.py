"""``python -m anomon_forensics``."""

from .cli import main

main()
