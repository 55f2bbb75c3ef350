"""One exception tree for the whole SDK.

Every error the library raises on purpose derives from :class:`LocarError`; the CLI turns any of them
into exit code 1 with the message. Subclasses carry structured fields so callers (servers, tests)
can react without parsing text; messages say what was wrong *and* how to fix it.
"""

from __future__ import annotations

from pathlib import Path


class LocarError(Exception):
    """Root of every error raised on purpose by LocAR."""


class LocarInputError(LocarError, ValueError):
    """A value handed to the library is invalid (NaN, out of range, unknown id...).

    ``field`` names the offending argument or message field, so servers can answer
    INVALID_ARGUMENT naming it.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.reason = message


class ConfigError(LocarError, ValueError):
    """A configuration (FilterConfig, scenario file, TOML fragment) is invalid.

    ``key`` is the dotted name of the offending key, e.g. ``"uwb.sigma_m"``.
    """

    def __init__(self, key: str, message: str, *, source: str | Path | None = None) -> None:
        where = f"{source}: " if source is not None else ""
        super().__init__(f"{where}{key}: {message}")
        self.key = key
        self.source = None if source is None else str(source)
        self.reason = message


class ScenarioError(ConfigError):
    """A scenario file is invalid (unknown key, wrong type, out of range)."""


class RecordingError(LocarError):
    """A recording (directory of CSV files, or a protobuf log) cannot be read or written.

    ``path`` and ``line`` (1-based, counting the header as line 1) point at the defect.
    """

    def __init__(self, path: str | Path, message: str, *, line: int | None = None) -> None:
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.line = line
        self.reason = message


class FileAccessError(LocarError):
    """A file or directory named by the user cannot be read or written (missing, a directory where a
    file is expected, no permission, read-only filesystem...).

    ``path`` is the offending path, ``option`` the command-line option (or config key) that named it,
    if any, and ``reason`` what the operating system said.
    """

    def __init__(self, path: str | Path, message: str, *, option: str | None = None) -> None:
        where = f"{option} {path}" if option else f"{path}"
        super().__init__(f"{where}: {message}")
        self.path = str(path)
        self.option = option
        self.reason = message


class MissingColumnError(RecordingError):
    """A CSV file lacks a required column."""


class BadValueError(RecordingError):
    """A cell is non-numeric, NaN/inf, or out of its allowed range."""


class NonUnitQuaternionError(RecordingError):
    """A quaternion's norm is not 1 within tolerance."""


class UnknownNodeError(RecordingError):
    """A row names a node that meta.toml does not declare."""


class TimeOrderError(RecordingError):
    """Time goes backwards within one node's (or one pair's) stream."""


class DuplicateRowError(RecordingError):
    """The same (time, node) or (time, pair) appears twice."""


class FramingError(LocarError):
    """A length-delimited message stream (log file, byte stream) is malformed.

    ``offset`` is the byte offset (from the start of the stream) of the frame that failed.
    """

    def __init__(self, offset: int, message: str) -> None:
        super().__init__(f"byte {offset}: {message}")
        self.offset = offset
        self.reason = message


class DatasetError(LocarError):
    """A public dataset (ROS bag, CSV table) cannot be imported: missing topic, unknown type, truncated."""


class DeviceError(LocarError):
    """A UWB board could not be reached or answered with an error."""


class DeviceNotFoundError(DeviceError):
    def __init__(self, identifier: str, message: str | None = None) -> None:
        super().__init__(message or f"no board found at {identifier!r}; check the cable or the BLE address")
        self.identifier = identifier


class CommandError(DeviceError):
    """The board answered an AT command with an error reply, or no complete reply came in time
    (``timed_out``)."""

    def __init__(self, command: str, reply: str, *, timed_out: bool = False) -> None:
        super().__init__(f"{command!r} failed: {reply}")
        self.command = command
        self.reply = reply
        self.timed_out = timed_out


class TransportError(LocarError):
    """A transport (MQTT, gRPC client) failed: broker unreachable, auth refused, payload malformed."""


class AuthError(TransportError):
    """A team token was missing or wrong."""
