"""radar-hil: mocks package."""
