"""The errors of the MCU link that a person has to act on (plain messages, no tracebacks)."""

from __future__ import annotations


class McuLinkError(Exception):
    """A problem with the MCU link that a person has to fix."""


class PortNotFoundError(McuLinkError):
    pass


class PortBusyError(McuLinkError):
    pass


class PortPermissionError(McuLinkError):
    pass


class WrongFirmwareError(McuLinkError):
    pass


class NoReplyError(McuLinkError):
    pass


class WrongBoardError(McuLinkError):
    """Another board (IDENT board_id) answers on the port: it is never armed."""
