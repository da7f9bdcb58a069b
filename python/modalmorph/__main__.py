"""``python -m modalmorph``: the command-line tool, as the installed ``modalmorph`` script."""
from .frontends.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
