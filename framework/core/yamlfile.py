"""The one YAML reader of every file linkbench loads: scenes, scenarios, animated scenarios.

PyYAML's safe loader, narrowed for files that may be hostile or simply wrong. Every refusal is
a ConfigError naming the file and where in it:

- anchors and aliases are refused: a few KB of nested aliases expand to gigabytes, and nothing
  in these formats needs them;
- a key repeated in one mapping is refused (YAML would silently keep the last), and so are
  merge keys ``<<`` (a mapping's keys are the ones written in it);
- ``1e-05`` is a number, as in YAML 1.2 (YAML 1.1 reads a float without a dot as text);
- the bytes must be UTF-8 (the error gives the byte offset of the first bad one);
- the file size, the nesting depth and the node count are bounded (the composer recurses once
  per level, so thousands of levels would end in a RecursionError);
- PyYAML's own errors (syntax, bad characters, values its constructors cannot build, such as
  a date 2001-13-45) become the same one-line error, with PyYAML's line and column.

libyaml's C parser is used for the events where PyYAML was built with it (several times faster
on large scenes); the composer and constructor, where the checks live, are always PyYAML's.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.resolver import Resolver

from framework.core.errors import ConfigError, LinkbenchError

MAX_FILE_BYTES = 8 * 2 ** 20
MAX_DEPTH = 64
MAX_NODES = 1_000_000
_MERGE = "tag:yaml.org,2002:merge"
# YAML 1.2's floats without a dot (1e-05, 2E3): YAML 1.1, PyYAML's, reads them as text, so a
# tolerance written 1e-05 would be refused as "not a number" with no word on why.
_FLOAT_WITHOUT_DOT = re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$")


def _clip(text: str, limit: int = 60) -> str:
    """``text``, cut to ``limit`` characters (a 5,000-digit number stays on one short line)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def short(value: Any) -> Any:
    """``value`` for an error message: itself when its repr is short, else its clipped repr
    (a 400-digit number or a long list keeps the message on one short line)."""
    text = repr(value)
    return value if len(text) <= 60 else _clip(text)


def key_text(name: Any) -> str:
    """A key found in a file, as it may appear in a one-line error: itself when it is short
    printable text, else its clipped repr (a key may hold a newline)."""
    if isinstance(name, str) and name.isprintable() and len(name) <= 60:
        return name
    return _clip(repr(name))


def _where(mark: Any) -> str:
    """``line L, column C`` (1-based) of a PyYAML mark."""
    return f"line {mark.line + 1}, column {mark.column + 1}"


class _Strict:
    """The checks, mixed in before PyYAML's Composer and SafeConstructor.

    Attributes:
        source: the file named in errors.
    """

    source: str = "<memory>"
    _depth: int = 0
    _nodes: int = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise ConfigError(self.source, _where(event.start_mark), f"alias *{event.anchor}",
                              "no YAML anchors or aliases (write the value out)")
        if getattr(event, "anchor", None) is not None:
            raise ConfigError(self.source, _where(event.start_mark), f"anchor &{event.anchor}",
                              "no YAML anchors or aliases (write the value out)")
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise ConfigError(self.source, _where(event.start_mark), f"more than {MAX_NODES} "
                              "values", f"at most {MAX_NODES} YAML values in one file")
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise ConfigError(self.source, _where(event.start_mark),
                                  f"nesting deeper than {MAX_DEPTH}",
                                  f"at most {MAX_DEPTH} nested lists or mappings")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            for key_node, _ in node.value:
                if key_node.tag == _MERGE:  # it would hide which keys a mapping holds
                    raise ConfigError(self.source, _where(key_node.start_mark), "merge key <<",
                                      "no YAML merge keys (write the keys out)")
            self.flatten_mapping(node)
            first: dict[Any, Any] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    seen = first.setdefault(key, key_node.start_mark)
                except TypeError:
                    continue  # PyYAML reports the unhashable key itself, with its mark
                if seen is not key_node.start_mark:
                    raise ConfigError(self.source, _where(key_node.start_mark), short(key),
                                      f"a key given once per mapping (first at {_where(seen)})")
        return super().construct_mapping(node, deep=deep)

    def construct_object(self, node: Any, deep: bool = False) -> Any:
        # PyYAML's constructors call int(), datetime() ...: their ValueErrors carry no mark.
        try:
            return super().construct_object(node, deep=deep)
        except LinkbenchError:
            raise
        except (ValueError, OverflowError, TypeError, AttributeError) as error:
            # AttributeError, TypeError: PyYAML's timestamp and other constructors assume that
            # an explicit tag's value matched their pattern.
            value = node.value if isinstance(node, yaml.ScalarNode) else node.tag
            raise ConfigError(self.source, _where(node.start_mark), _clip(value),
                              f"a value YAML can build ({_clip(str(error))})") from None


class StrictLoader(_Strict, yaml.SafeLoader):
    """PyYAML's pure-Python SafeLoader with the checks of this module."""

    def __init__(self, stream: str, source: str = "<memory>"):
        super().__init__(stream)
        self.source = source


StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_WITHOUT_DOT,
                                   list("-+0123456789"))

if yaml.__with_libyaml__:
    from yaml._yaml import CParser

    class StrictCLoader(_Strict, Composer, CParser, SafeConstructor, Resolver):
        """libyaml's parser (events only) under PyYAML's composer and safe constructor, with
        the checks of this module; the same documents and errors as StrictLoader."""

        def __init__(self, stream: str, source: str = "<memory>"):
            CParser.__init__(self, stream)
            Composer.__init__(self)
            SafeConstructor.__init__(self)
            Resolver.__init__(self)
            self.source = source

    StrictCLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_WITHOUT_DOT,
                                        list("-+0123456789"))
    LOADERS: tuple[type, ...] = (StrictCLoader, StrictLoader)
else:
    LOADERS = (StrictLoader,)


def parse_yaml(text: str, source: str = "<memory>", loader: type | None = None) -> Any:
    """Parses one YAML document with the checks of this module.

    Args:
        text: the document.
        source: the file named in errors.
        loader: one of LOADERS (default: the first, the fastest available).
    Returns:
        The document's value (None for an empty document).
    Raises:
        ConfigError: an alias or anchor, a repeated key, nesting or size over the bounds, or
            invalid YAML; naming ``source``, the line and the column.
    """
    instance = None
    try:
        instance = (loader or LOADERS[0])(text, source)
        return instance.get_single_data()
    except UnicodeEncodeError as error:  # a lone surrogate in text that did not come from read_text
        raise ConfigError(source, f"character {error.start}", text[error.start],
                          "UTF-8 text") from None
    except yaml.MarkedYAMLError as error:
        mark = error.problem_mark or error.context_mark
        where = _where(mark) if mark is not None else "<yaml>"
        raise ConfigError(source, where, error.problem or error.context, "valid YAML") from None
    except yaml.reader.ReaderError as error:
        raise ConfigError(source, f"character {error.position}", chr(error.character)
                          if isinstance(error.character, int) else error.character,
                          "printable characters only (valid YAML)") from None
    except yaml.YAMLError as error:
        raise ConfigError(source, "<yaml>", str(error).splitlines()[0], "valid YAML") from None
    finally:
        if instance is not None:
            instance.dispose()


def read_text(path: str | Path, what: str = "YAML file") -> str:
    """The UTF-8 text of a regular file of at most MAX_FILE_BYTES.

    Raises:
        ConfigError: the file is missing, unreadable, not a regular file, too large, or not
            UTF-8 (naming the byte offset of the first bad byte).
    """
    path = Path(path)
    try:
        regular, exists = path.is_file(), path.exists()
    except (OSError, ValueError) as error:  # ValueError: a NUL byte in the path
        raise ConfigError(path, "<file>", str(error), f"a readable {what}") from None
    if not regular:  # outside the try: ConfigError is a ValueError too
        raise ConfigError(path, "<file>", "missing" if not exists else "not a file",
                          f"a readable {what}")
    try:
        with path.open("rb") as stream:
            data = stream.read(MAX_FILE_BYTES + 1)
    except (OSError, ValueError) as error:  # ValueError: a NUL byte in the path
        raise ConfigError(path, "<file>", str(error), f"a readable {what}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(path, "<file>", f"more than {MAX_FILE_BYTES} bytes",
                          f"a {what} of at most {MAX_FILE_BYTES // 2 ** 20} MiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(path, f"byte {error.start}", data[error.start:error.start + 4],
                          "UTF-8 text") from None


def load_yaml(path: str | Path, what: str = "YAML file") -> Any:
    """Reads and parses one YAML file (``read_text`` then ``parse_yaml``).

    Args:
        path: the file.
        what: what the file should be, for the error of an unreadable one (``scene file``).
    Raises:
        ConfigError: see ``read_text`` and ``parse_yaml``.
    """
    return parse_yaml(read_text(path, what), str(path))
