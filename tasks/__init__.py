"""Thin Prefect tasks over the library: load, call, write atomically, log, return a small reference."""
