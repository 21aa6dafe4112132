"""``python -m pfjax.eval ...``: the same as ``pfjax eval ...`` without importing the other commands."""
import argparse
import sys

from pfjax.errors import DatasetError
from pfjax.eval import cli

parser = argparse.ArgumentParser(prog="python -m pfjax.eval", description=cli.__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
cli.add_arguments(parser)
args = parser.parse_args()
try:
    sys.exit(cli.run(args))
except DatasetError as e:
    print(f"pfjax eval: error: {e}", file=sys.stderr)
    sys.exit(2)
