from lattune_tui.cli import main

# guarded: a local Dask cluster's worker processes import this module again when they start
if __name__ == "__main__":
    raise SystemExit(main())
