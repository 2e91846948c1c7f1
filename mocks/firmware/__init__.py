"""Mock board firmware: protocol core, tables, runner."""
