"""One exception tree for the whole package.

Library code raises these with a message that names the file, key or frame and says what to do.
Only the CLI and the service turn them into exit codes (RgsEdgeError -> 2 with one line).
"""

from __future__ import annotations


class RgsEdgeError(Exception):
    """Base of every error rgs-edge raises on purpose."""


class ConfigError(RgsEdgeError):
    """A config file, key or value is wrong (names the key path)."""


class SourceError(RgsEdgeError):
    """A dataset or sensor cannot be read (names the file/line or device)."""


class EndOfStream(RgsEdgeError):
    """A source has no more frames. Not a failure: the pipeline drains and stops."""


class ModelError(RgsEdgeError):
    """A model file is missing, corrupt, mismatched with the manifest, or produced bad output."""


class ShapeError(RgsEdgeError, ValueError):
    """An array has the wrong shape or dtype at a stage boundary."""


class OutputError(RgsEdgeError):
    """An output cannot be written (full or read-only disk, existing target, an OUT that is a
    file, a locked or foreign OUT); names the path, and the free space for a full disk. `errno`
    when it comes from an OSError."""

    errno: int | None = None


class BenchError(RgsEdgeError):
    """A benchmark cannot run as asked (names the option or revision and what to do)."""


class StageError(RgsEdgeError):
    """A pipeline stage raised; carries the stage name and the original cause.

    `is_bug`: the cause is not an RgsEdgeError (disk failures arrive as OutputError), i.e. a defect in
    the code rather than bad input or environment; the CLI then exits 1 and points to the
    traceback (`traceback`: the cause's full traceback text, kept for run.json)."""

    def __init__(self, stage: str, cause: BaseException, frame_id: int | None = None):
        import traceback

        self.stage = stage
        self.cause = cause
        self.frame_id = frame_id
        self.traceback = "".join(traceback.format_exception(type(cause), cause, cause.__traceback__))
        where = f" at frame {frame_id}" if frame_id is not None else ""
        # One line: the CLI prints this as the whole error message, and journald shows one line
        # per record; a multi-line cause (numpy, onnxruntime) is collapsed.
        text = " ".join(str(cause).split())
        super().__init__(f"stage '{stage}' failed{where}: {type(cause).__name__}: {text}")

    @property
    def is_bug(self) -> bool:
        cause = self.cause
        while isinstance(cause, StageError):  # a stage's worker thread wraps its own failures
            cause = cause.cause
        return not isinstance(cause, RgsEdgeError)
