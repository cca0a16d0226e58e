"""Subcommands of ``ecat-arm``; one module each (see ecat_arm.cli)."""
