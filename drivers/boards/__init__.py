"""Typed drivers of the three bench boards, on top of :class:`drivers.client.Client`."""
from drivers.boards.adc import ADCBoard
from drivers.boards.base import Board
from drivers.boards.modulator import Modulator
from drivers.boards.rf_switch import RFSwitch

__all__ = ["ADCBoard", "Board", "Modulator", "RFSwitch"]
