"""``python -m valrod``: the same command as ``valrod`` (valrod.cli.main)."""

from valrod.cli import main

if __name__ == "__main__":
    main(prog_name="valrod")
