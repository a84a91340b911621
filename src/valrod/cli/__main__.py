"""``python -m valrod.cli``: the ``valrod`` group itself, without the entry point's BLAS setup
(``python -m valrod`` and the ``valrod`` script go through valrod._entry)."""

from valrod.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
