"""Typed configuration loaded from YAML, with validation that names file and field.

Every configuration in bulletrace is a dataclass. :func:`from_mapping` builds one
from a parsed YAML mapping, checking each field against its type annotation, and
raises :class:`ConfigError` with the file, the dotted field path and what was
expected when something is wrong.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml

from bulletrace.files import UnsafeFileError, read_bytes

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file or mapping is invalid.

    Attributes:
        source: the file (or a description of the mapping's origin).
        field: dotted path of the offending field, e.g. ``gates[3].position``.
        expected: what the field should have been.
    """

    def __init__(self, source: str, field: str, expected: str, got: Any = dataclasses.MISSING):
        self.source, self.field, self.expected = source, field, expected
        msg = f"{source}: field '{field}': expected {expected}"
        if got is not dataclasses.MISSING:
            msg += f", got {short_repr(got)}"
        super().__init__(msg)


def short_repr(value: Any, limit: int = 120) -> str:
    """``repr(value)`` cut to ``limit`` characters (a message never repeats a huge value)."""
    if isinstance(value, (list, tuple, dict, str, bytes)) and len(value) > 4 * limit:
        value = value[: 4 * limit] if not isinstance(value, dict) else dict(list(value.items())[:limit])
    try:
        text = repr(value)
    except RecursionError:
        text = f"<a {type(value).__name__} that refers to itself>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A YAML mapping names the same key twice (PyYAML's own loaders keep the last silently)."""

    def __init__(self, key: Any, first: yaml.Mark, again: yaml.Mark):
        self.key, self.first, self.again = key, first, again
        super().__init__("while constructing a mapping", first, f"found duplicate key {key!r}", again)


#: Largest number of YAML nodes a document may expand to (aliases counted as copies of what
#: they refer to). A track or manifest has a few thousand; an "alias bomb" (a few lines of
#: nested aliases that expand to billions of nodes) is refused before anything walks it.
MAX_YAML_NODES = 200_000
#: Largest YAML file read: 4 MiB. The shipped tracks are ~1 KB and the flat laps' manifest (36 laps)
#: 32 KB; a manifest of 2 x 1000 laps (the split limit) is ~2 MB. Checked before any parsing.
MAX_YAML_BYTES = 4 << 20


class YamlTooLargeError(yaml.YAMLError):
    """A YAML document whose aliases expand beyond :data:`MAX_YAML_NODES` nodes, or refer to themselves."""


def expanded_size(root: yaml.Node | None, limit: int = MAX_YAML_NODES) -> int:
    """Nodes ``root`` expands to when every alias is replaced by a copy of its target.

    Shared nodes are sized once (memoised), so the count costs the document's own size;
    raises :class:`YamlTooLargeError` beyond ``limit`` or on a node that contains itself.
    """
    sizes: dict[int, int] = {}
    busy: set[int] = set()

    def size(node: yaml.Node) -> int:  # depth is bounded by PyYAML's own nesting
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in busy:
            raise YamlTooLargeError("an alias refers to a node that contains it (a recursive document)")
        busy.add(key)
        n = 1
        if isinstance(node, yaml.SequenceNode):
            n += sum(size(v) for v in node.value)
        elif isinstance(node, yaml.MappingNode):
            n += sum(size(k) + size(v) for k, v in node.value)
        busy.discard(key)
        if n > limit:
            raise YamlTooLargeError(f"the document expands to more than {limit} nodes (aliases of aliases: "
                                    "an 'alias bomb'?)")
        sizes[key] = n
        return n

    return 0 if root is None else size(root)


class UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a mapping with a repeated key (:class:`DuplicateKeyError`)
    and a document that expands beyond :data:`MAX_YAML_NODES` nodes (:class:`YamlTooLargeError`).

    Keys brought in by a merge (``<<: *anchor``) may still be overridden, as YAML intends.
    """

    def get_single_data(self) -> Any:
        """The document's single node, with duplicate keys refused (as ``SafeLoader.get_single_data``)."""
        node = self.get_single_node()
        expanded_size(node)
        return None if node is None else self.construct_document(node)

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        """Each node as the parser reaches it, counted: a document of more than :data:`MAX_YAML_NODES`
        nodes is refused while it is read, before it is built in full.
        """
        self._composed = getattr(self, "_composed", 0) + 1
        if self._composed > MAX_YAML_NODES:
            raise YamlTooLargeError(f"the document has more than {MAX_YAML_NODES} nodes (a track or a lap set's "
                                    "manifest has a few thousand)")
        return super().compose_node(parent, index)

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[Any, Any]:
        """A mapping node as a dict; a key given twice is a ConfigError naming it."""
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, yaml.Node] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:  # unhashable: the base constructor says so
                    continue
                if first is not None:
                    raise DuplicateKeyError(key, first.start_mark, key_node.start_mark)
                seen[key] = key_node
        return super().construct_mapping(node, deep)


def _yaml_problem(e: yaml.MarkedYAMLError) -> str:
    """PyYAML's error as one line: the problem, where (line and column, 1-based) and its context."""
    mark = e.problem_mark or e.context_mark
    where = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
    context = f", {e.context}" if e.context else ""
    if e.context and e.context_mark is not None and e.context_mark is not mark:
        context += f" (line {e.context_mark.line + 1})"
    return " ".join(f"{e.problem or 'not YAML'}{where}{context}".split())


def _key_path(text: str, mark: yaml.Mark) -> str | None:
    """Dotted path (``gates[3].yaw_deg``) of the mapping key that starts at ``mark`` in ``text``."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None
    stack, seen = [(root, "")], set()
    while stack:
        node, path = stack.pop()
        if node is None or id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                name = k.value if isinstance(k, yaml.ScalarNode) else "?"
                p = f"{path}.{name}" if path else str(name)
                if k.start_mark.index == mark.index:
                    return p
                stack.append((v, p))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(node.value))
    return None


def load_yaml(path: str | Path, top: type = dict) -> Any:
    """Read a YAML file whose top level is a mapping (or ``top``).

    The file must be a regular file of at most :data:`MAX_YAML_BYTES`, UTF-8 text (a byte-order
    mark is allowed), hold and expand to at most :data:`MAX_YAML_NODES` nodes and name every key
    of a mapping once; anything else is a :class:`ConfigError` naming the file, in one line.
    """
    path = Path(path)
    src = str(path)
    try:
        raw = read_bytes(path, "a YAML file", MAX_YAML_BYTES)
    except FileNotFoundError:
        raise ConfigError(src, "<file>", "an existing YAML file") from None
    except UnsafeFileError as e:  # a directory, a FIFO or device, too large, no permission, ...
        raise ConfigError(src, "<file>", f"a readable YAML file of sane size ({str(e).split(': ', 1)[-1]})") \
            from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise ConfigError(src, "<file>", f"a UTF-8 text file (byte 0x{raw[e.start]:02x} on line {line} is not "
                                         "UTF-8: a binary file, or text saved as Latin-1?)") from None
    loader = None
    try:
        loader = UniqueKeyLoader(text)  # checks for unprintable characters here
        loader.name = src  # YAML error marks name the file, not "<unicode string>"
        data = loader.get_single_data()
    except DuplicateKeyError as e:
        where = _key_path(text, e.again) or str(e.key)
        raise ConfigError(src, where, f"each key once per mapping (duplicate key {e.key!r} at line "
                                      f"{e.again.line + 1} column {e.again.column + 1}, first at line "
                                      f"{e.first.line + 1} column {e.first.column + 1})") from None
    except YamlTooLargeError as e:
        raise ConfigError(src, "<file>", f"a YAML document of sane size ({e})") from None
    except yaml.reader.ReaderError as e:
        line = text[:e.position].count("\n") + 1
        raise ConfigError(src, "<file>", f"a UTF-8 text file without control characters (character "
                                         f"#x{e.character:04x} on line {line}: a binary file?)") from None
    except yaml.MarkedYAMLError as e:  # one line: PyYAML's own message quotes the lines with a caret
        raise ConfigError(src, "<file>", f"valid YAML ({_yaml_problem(e)})") from None
    except yaml.YAMLError as e:
        raise ConfigError(src, "<file>", f"valid YAML ({' '.join(str(e).split())})") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as e:  # e.g. a timestamp 2024-13-45
        raise ConfigError(src, "<file>", f"valid YAML ({type(e).__name__}: {e})") from None
    finally:
        if loader is not None:
            loader.dispose()
    if not isinstance(data, top):
        raise ConfigError(src, "<top level>", "a mapping" if top is dict else f"a {top.__name__}",
                          type(data).__name__)
    return data


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _convert(value: Any, tp: Any, source: str, field: str) -> Any:
    """``value`` read as type ``tp`` (ConfigError naming ``source`` and ``field`` when it is not one)."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        return _convert_union(value, typing.get_args(tp), source, field)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(source, field, f"a mapping ({tp.__name__})", value)
        return from_mapping(tp, value, source, prefix=field + ".")
    if origin in (tuple, list):
        return _convert_sequence(value, origin, typing.get_args(tp), source, field)
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(source, field, "one of " + ", ".join(map(repr, typing.get_args(tp))), value)
        return value
    if tp in _SCALARS:
        return _convert_scalar(value, tp, source, field)
    raise TypeError(f"unsupported config type {tp!r} for {field}")


def _convert_union(value: Any, args: tuple[Any, ...], source: str, field: str) -> Any:
    """The first member type ``value`` reads as (None for an optional field)."""
    if value is None and type(None) in args:
        return None
    errors = []
    for a in args:
        if a is type(None):
            continue
        try:
            return _convert(value, a, source, field)
        except ConfigError as e:
            errors.append(e.expected)
    raise ConfigError(source, field, " or ".join(errors), value)


def _convert_sequence(value: Any, origin: Any, args: tuple[Any, ...], source: str, field: str) -> Any:
    """A list (``list[T]``) or a tuple (``tuple[T, ...]`` or fixed ``tuple[A, B]``), item by item."""
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, field, "a list", value)
        return [_convert(v, args[0], source, f"{field}[{i}]") for i, v in enumerate(value)]
    if not isinstance(value, (list, tuple)):
        raise ConfigError(source, field, f"a list of {len(args)} items", value)
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_convert(v, args[0], source, f"{field}[{i}]") for i, v in enumerate(value))
    if len(value) != len(args):
        raise ConfigError(source, field, f"a list of {len(args)} items", value)
    return tuple(_convert(v, a, source, f"{field}[{i}]") for i, (v, a) in enumerate(zip(value, args)))


def _convert_scalar(value: Any, tp: type, source: str, field: str) -> Any:
    """A finite float, an int (not a bool), a bool or a str."""
    if tp is float:
        if _is_number(value):
            try:
                f = float(value)
            except OverflowError:  # an integer beyond the float range
                f = math.inf
            if math.isfinite(f):
                return f
        raise ConfigError(source, field, "a finite number", value)
    ok = isinstance(value, tp) and (tp is bool or not isinstance(value, bool))
    if not ok:
        raise ConfigError(source, field, _SCALARS[tp], value)
    return value


_SCALARS: dict[type, str] = {float: "a finite number", int: "an integer", bool: "true or false", str: "a string"}


def from_mapping(cls: type[T], data: dict[str, Any], source: str = "<mapping>", prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, validating every field.

    Unknown keys and missing required fields are errors; fields with defaults may be
    omitted. After construction the dataclass's own ``validate(source, prefix)``
    method, if it has one, checks value ranges.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]  # T: a dataclass type
    for key in data:
        if key not in fields:
            raise ConfigError(source, prefix + str(key), "one of the known fields " + ", ".join(fields))
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], source, prefix + name)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(source, prefix + name, f"a value (required field of {cls.__name__})")
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        validate(source, prefix)
    return obj


def to_mapping(obj: Any) -> Any:
    """Dataclass (nested) to plain YAML-friendly Python objects."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_mapping(v) for v in obj]
    return obj


#: Flights per lap: the study flies 3; 1000 × 36 laps is ~10 CPU-days with the camera.
MAX_REPETITIONS = 1000
#: m and m/s, uniform ± start perturbation on each axis: the paper's is 0.2 m / 0.5 m/s; beyond
#: 10 m the drone starts outside the 30 m-wide arena or inside a gate, and beyond 10 m/s it
#: starts in a crash, not in a recoverable error.
MAX_PERTURB_POS = 10.0
MAX_PERTURB_VEL = 10.0
#: Hz: the paper's camera runs at 15 Hz, a racing FPV camera at most 60-120 Hz; the physics
#: rate bounds it too (a frame needs a physics step).
MAX_CAMERA_HZ = 100.0
#: px, camera image sides: below 8 px nothing is left to see; above 2048 px a TinyRenderer frame
#: takes seconds and 12 MB (the networks read 400×300 at most, the paper's camera is 800×600).
MIN_IMAGE_SIDE, MAX_IMAGE_SIDE = 8, 2048
#: Random tracks one job draws (each is a track file, its laps and a planning run of seconds).
MAX_RANDOM_TRACKS = 1000
SEED_LIMIT = 2**32  # numpy's SeedSequence entropy words

#: What a flight's policy sees: the simulator's truth, the EKF over the IMU and a motion-capture-like
#: pose sensor, or the drone's own sensors (onboard; the two ablations switch one component off).
STATE_SOURCES = ("ground_truth", "estimate", "onboard", "onboard_without_gates", "onboard_without_odometry")

#: field name -> (check, expected), for the fields a flight config may have: the one statement of
#: each rule, used by :func:`check_flight_settings` and by the command-line options
#: (:func:`bulletrace.commands.cli.add_config_options`), which parse with the same checks.
FLIGHT_CHECKS: dict[str, tuple[Any, str]] = {
    "repetitions": (lambda v: 1 <= v <= MAX_REPETITIONS, f"an integer in [1, {MAX_REPETITIONS}]"),
    "perturb_pos": (lambda v: math.isfinite(v) and 0 <= v <= MAX_PERTURB_POS,
                    f"a value in [0, {MAX_PERTURB_POS:g}] m"),
    "perturb_vel": (lambda v: math.isfinite(v) and 0 <= v <= MAX_PERTURB_VEL,
                    f"a value in [0, {MAX_PERTURB_VEL:g}] m/s"),
    "seed": (lambda v: 0 <= v < SEED_LIMIT, "an integer in [0, 2**32) (a seed)"),
    "width": (lambda v: MIN_IMAGE_SIDE <= v <= MAX_IMAGE_SIDE,
              f"an image width in [{MIN_IMAGE_SIDE}, {MAX_IMAGE_SIDE}] px"),
    "height": (lambda v: MIN_IMAGE_SIDE <= v <= MAX_IMAGE_SIDE,
               f"an image height in [{MIN_IMAGE_SIDE}, {MAX_IMAGE_SIDE}] px"),
    "camera_hz": (lambda v: math.isfinite(v) and 0 < v <= MAX_CAMERA_HZ, f"a rate in (0, {MAX_CAMERA_HZ:g}] Hz"),
    "state_source": (lambda v: v in STATE_SOURCES, f"one of {', '.join(STATE_SOURCES)}"),
}


def check_flight_settings(cfg: Any, source: str, prefix: str = "") -> None:
    """Raise :class:`ConfigError` naming ``source`` and the field for the first shared flight
    setting of ``cfg`` outside its limit (fields ``cfg`` lacks are skipped).
    """
    for name, (ok, expected) in FLIGHT_CHECKS.items():
        if not hasattr(cfg, name):
            continue
        v = getattr(cfg, name)
        try:
            good = bool(ok(v))
        except TypeError:
            good = False
        if not good:
            raise ConfigError(source, prefix + name, expected, v)
    physics_hz = getattr(cfg, "physics_hz", None)
    if physics_hz is not None and hasattr(cfg, "camera_hz") and not cfg.camera_hz <= physics_hz:
        raise ConfigError(source, prefix + "camera_hz", f"a rate <= physics_hz ({physics_hz:g} Hz)", cfg.camera_hz)



@dataclass
class FlightSettings:
    """The settings every flying job shares, declared once: collection (:class:`CollectConfig`),
    evaluation (:class:`EvalConfig`) and DAgger (:class:`DaggerConfig`) are subclasses (each may
    change a default: the evaluation's starts are perturbed, a collection's are not) and validate
    them with :func:`check_flight_settings`, one set of limits.

    ``track``: a track name under ``worlds/`` or a YAML path; ``laps_dir``: its laps folder (None:
    next to the track file); ``perturb_pos`` / ``perturb_vel``: uniform ± start perturbation on each
    axis (m, m/s); ``seed``: every flight derives its own from it; ``width`` / ``height`` (px) and
    ``camera_hz`` (Hz): the FPV camera; ``state_source``: what the flying policy sees, the
    simulator's ``ground_truth`` or the on-board EKF's ``estimate``.
    """

    track: str = "flat"
    laps_dir: str | None = None
    perturb_pos: float = 0.0
    perturb_vel: float = 0.0
    seed: int = 0
    width: int = 400
    height: int = 300
    camera_hz: float = 15.0
    state_source: str = "ground_truth"

    def validate_flight(self, source: str, prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first shared setting out of its limit."""
        check_flight_settings(self, source, prefix)
