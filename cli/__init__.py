"""The `adaptigraph` command line. It runs flows, so it sits above them, outside the library packages.

values: parsing command-line values; servers: the embedded Prefect server; commands: one function per
subcommand; parser: the argument parser; main: the entry point (signals, known errors, the --json result).
"""
