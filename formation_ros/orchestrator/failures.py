"""How the errors of a `formation` verb become its message on stderr and its exit code (SPEC)."""

from dataclasses import dataclass
import sys
from typing import Callable, Sequence


@dataclass(frozen=True)
class Failure:
    """An error a verb may raise: what it prints and the exit code it gives."""

    error: type[Exception]
    message: str  # str.format'ed with `error` and the verb's arguments
    code: int


def exit_code(verb: Callable[[], int], failures: Sequence[Failure], **names: object) -> int:
    """`verb()`'s exit code, or that of the first failure it raised, its message printed."""
    try:
        return verb()
    except tuple(failure.error for failure in failures) as error:
        failure = next(failure for failure in failures if isinstance(error, failure.error))
        try:
            print('formation: ' + failure.message.format(error=error, **names), file=sys.stderr)
        except OSError:  # no terminal any more (it hung up: SIGHUP); the exit code still tells
            pass
        return failure.code
