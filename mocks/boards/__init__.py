"""Mock firmware of the three bench boards (modulator, RF switch, ADC board)."""
