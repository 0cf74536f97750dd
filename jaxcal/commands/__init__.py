"""One module per CLI subcommand (discovered by jaxcal.cli); each defines register(subparsers)."""
