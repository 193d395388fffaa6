"""Entry point of the ``stack`` console script (placeholder, filled below)."""
import sys

def main(argv=None) -> int:
    print("stack: no commands yet", file=sys.stderr)
    return 2
