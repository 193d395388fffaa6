"""Command-line interface: ``stack <domain> <command>``."""
