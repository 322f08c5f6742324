"""Run the anomon-forensics command line from a checkout: ``python cli.py inspect LOG``."""

from anomon_forensics.cli import main

if __name__ == "__main__":
    main()
