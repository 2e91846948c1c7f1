"""radar-hil: drivers package."""
