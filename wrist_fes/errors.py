# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The one error hierarchy of wrist_fes.

Every error names the bad value and, where one exists, the allowed range.
"""


class WristFesError(Exception):
    """Base class of every wrist_fes error."""


class ProtocolError(WristFesError, ValueError):
    """A frame on the serial link is malformed."""


class FramingError(ProtocolError):
    """COBS decoding failed or the frame is empty."""


class CrcError(ProtocolError):
    """The CRC-16 of a frame does not match its contents."""


class LengthError(ProtocolError):
    """A packet's payload has the wrong size for its type."""


class UnknownTypeError(ProtocolError):
    """A packet carries a type byte that protocol v1 does not define."""


class LinkError(WristFesError, OSError):
    """The serial port cannot be opened, read or written."""


class ConfigError(WristFesError, ValueError):
    """A parameter or subject YAML key is missing, of the wrong type or out of range."""


class ModelError(WristFesError, ValueError):
    """A model is asked for something outside its valid range."""


class IdentificationError(WristFesError):
    """Identification data are missing or unusable."""


class BagError(WristFesError):
    """A bag cannot be read or lacks the topics an analysis needs."""


class ControlError(WristFesError, ValueError):
    """A controller is stepped with an invalid time step or a non-finite input."""


class TuningError(WristFesError):
    """
    No controller design met the tuning constraints.

    ``fallback`` holds a conservative design that meets stricter margins (a slow
    integral-only law), for a caller that chooses to use it knowingly.
    """

    def __init__(self, message: str, fallback: object = None) -> None:
        """Keep the message and the conservative fallback design."""
        super().__init__(message)
        self.fallback = fallback


class UnverifiedGainsError(ConfigError):
    """A subject file's gains were not verified on the person by the tuning check."""


class ProfileError(ConfigError):
    """A reference profile is malformed: refused before anything moves."""
