"""A bad flag value ends a command with one line that names the flag, not draccus' traceback."""

from collections.abc import Iterator
from contextlib import contextmanager

from draccus.utils import DecodingError, ParsingError


def input_error(error: ParsingError) -> BaseException:
    """What a config's `__post_init__` raised, under draccus' "Couldn't instantiate" wrappers; a field's
    `DecodingError` as it is, since its message names the field."""
    while isinstance(error, ParsingError) and not isinstance(error, DecodingError) and error.__cause__ is not None:
        error = error.__cause__
    return error


@contextmanager
def one_line_input_errors(prog: str) -> Iterator[None]:
    """Turns a `ParsingError` raised while parsing flags into `SystemExit("<prog>: error: ...")`."""
    try:
        yield
    except ParsingError as error:
        raise SystemExit(f"{prog}: error: {input_error(error)}") from None
