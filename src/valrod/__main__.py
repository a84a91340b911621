"""``python -m valrod``: the same command as ``valrod`` (valrod._entry.main)."""

from valrod._entry import main

if __name__ == "__main__":
    main()
