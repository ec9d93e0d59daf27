"""Exceptions raised at the core's public entry points."""


class FourWDError(ValueError):
    """Base class: every bad value the core refuses is a ``ValueError``."""


class ParameterError(FourWDError):
    """A model parameter (or parameters file) is invalid; the message names the key."""


class InputError(FourWDError):
    """A state, input or scenario value is invalid; the message names it."""
