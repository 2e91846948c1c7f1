"""radar-hil: hil package."""
