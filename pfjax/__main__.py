from pfjax.cli import entry

entry()
