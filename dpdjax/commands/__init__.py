"""Command implementations wired into `dpdjax.cli` (imports kept lazy for start-up)."""
