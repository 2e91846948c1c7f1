"""Declarative message schema: the single source of truth of the wire format.

A message body is a frozen dataclass whose fields are annotated with a wire type::

    @message(0x0002, "PING", Direction.REQUEST)
    @dataclass(frozen=True)
    class PingRequest:
        nonce: Annotated[int, U32] = 0

From these declarations the codec (:func:`encode_payload`, :func:`decode_payload`), the
documentation table and the :func:`schema_hash` are derived, so they cannot disagree.

Encoding rules (``docs/protocol.md``): fields in declaration order, little-endian, no
padding; ``Str`` is a u16 byte count + UTF-8, ``Bytes`` a u32 byte count + bytes.
Payloads extend append-only: a decoder ignores bytes after the fields it knows, and fields
missing at the end of a shorter (older) payload take their declared defaults.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import struct
import typing
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Callable, TypeVar

from firmware_protocol.errors import SchemaError


class Direction(IntEnum):
    """Which way a message body travels."""

    REQUEST = 0  #: host -> device
    RESPONSE = 1  #: device -> host, reply to a request of the same msg_id
    STREAM = 2  #: device -> host, unsolicited


@dataclass(frozen=True)
class WireType:
    """A wire type: a fixed-size ``struct`` code, or a length-prefixed variable field."""

    name: str
    code: str = ""  # struct format character for fixed types
    prefix: str = ""  # struct code of the length prefix for variable types
    text: bool = False

    @property
    def fixed(self) -> bool:
        return bool(self.code)

    @property
    def size(self) -> int:
        return struct.calcsize("<" + self.code) if self.code else 0


U8 = WireType("u8", "B")
U16 = WireType("u16", "H")
U32 = WireType("u32", "I")
U64 = WireType("u64", "Q")
I8 = WireType("i8", "b")
I16 = WireType("i16", "h")
I32 = WireType("i32", "i")
I64 = WireType("i64", "q")
F32 = WireType("f32", "f")
F64 = WireType("f64", "d")
Str = WireType("str", prefix="H", text=True)
Bytes = WireType("bytes", prefix="I")


@dataclass(frozen=True)
class Unit:
    """Physical unit of a field, for documentation and the schema hash (SI: "Hz", "s")."""

    symbol: str


@dataclass(frozen=True)
class FieldSpec:
    """One field of a message body as the codec sees it."""

    name: str
    wire: WireType
    unit: str
    default: Any


@dataclass(frozen=True)
class _Group:
    """Consecutive fixed fields packed with one precompiled ``struct.Struct``."""

    fields: tuple[FieldSpec, ...]
    packer: struct.Struct


@dataclass(frozen=True)
class MessageSpec:
    """A message body type: its id, name, direction, dataclass and compiled codec."""

    msg_id: int
    name: str
    direction: Direction
    cls: type
    fields: tuple[FieldSpec, ...]
    doc: str
    _layout: tuple[_Group | FieldSpec, ...] = dataclasses.field(repr=False, default=())

    def describe(self) -> dict[str, Any]:
        """Canonical description (used for docs and the schema hash)."""
        return {
            "id": self.msg_id,
            "name": self.name,
            "direction": self.direction.name,
            "fields": [[f.name, f.wire.name, f.unit] for f in self.fields],
        }


#: (msg_id, direction) -> spec, filled by :func:`message`.
REGISTRY: dict[tuple[int, Direction], MessageSpec] = {}
_BY_CLASS: dict[type, MessageSpec] = {}

T = TypeVar("T")


def message(msg_id: int, name: str, direction: Direction) -> Callable[[type[T]], type[T]]:
    """Class decorator registering a dataclass as the body of ``msg_id`` in ``direction``."""

    def register(cls: type[T]) -> type[T]:
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"{cls.__name__} must be a dataclass")
        key = (msg_id, direction)
        if key in REGISTRY:
            raise TypeError(f"msg_id 0x{msg_id:04x} {direction.name} declared twice ({cls.__name__})")
        hints = typing.get_type_hints(cls, include_extras=True)
        specs = []
        for f in dataclasses.fields(cls):
            meta = getattr(hints[f.name], "__metadata__", ())
            wire = next((m for m in meta if isinstance(m, WireType)), None)
            if wire is None:
                raise TypeError(f"{cls.__name__}.{f.name} has no wire type annotation")
            unit = next((m.symbol for m in meta if isinstance(m, Unit)), "")
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                raise TypeError(f"{cls.__name__}.{f.name} needs a default (append-only decoding)")
            specs.append(FieldSpec(f.name, wire, unit, default))
        spec = MessageSpec(
            msg_id, name, direction, cls, tuple(specs), (cls.__doc__ or "").strip(), _compile(specs)
        )
        REGISTRY[key] = spec
        _BY_CLASS[cls] = spec
        return cls

    return register


def _compile(specs: list[FieldSpec]) -> tuple[_Group | FieldSpec, ...]:
    layout: list[_Group | FieldSpec] = []
    run: list[FieldSpec] = []
    for f in specs + [None]:  # type: ignore[list-item]
        if f is not None and f.wire.fixed:
            run.append(f)
            continue
        if run:
            layout.append(_Group(tuple(run), struct.Struct("<" + "".join(x.wire.code for x in run))))
            run = []
        if f is not None:
            layout.append(f)
    return tuple(layout)


def spec_of(body: Any) -> MessageSpec:
    """The :class:`MessageSpec` of a message body instance or class."""
    cls = body if isinstance(body, type) else type(body)
    try:
        return _BY_CLASS[cls]
    except KeyError:
        raise SchemaError(f"{cls.__name__} is not a registered message body") from None


def lookup(msg_id: int, direction: Direction) -> MessageSpec:
    """The spec of ``msg_id`` travelling in ``direction``; :class:`SchemaError` if none."""
    try:
        return REGISTRY[(msg_id, direction)]
    except KeyError:
        raise SchemaError(f"unknown msg_id 0x{msg_id:04x} for direction {direction.name}") from None


def encode_payload(body: Any) -> bytes:
    """Encode a registered message body to its payload bytes."""
    spec = spec_of(body)
    parts: list[bytes] = []
    for item in spec._layout:
        if isinstance(item, _Group):
            values = [getattr(body, f.name) for f in item.fields]
            try:
                parts.append(item.packer.pack(*values))
            except struct.error as exc:
                raise SchemaError(f"{spec.name}: cannot encode {dict(zip([f.name for f in item.fields], values))}: {exc}") from None
        else:
            raw = getattr(body, item.name)
            data = raw.encode("utf-8") if item.wire.text else bytes(raw)
            limit = (1 << (8 * struct.calcsize(item.wire.prefix))) - 1
            if len(data) > limit:
                raise SchemaError(f"{spec.name}.{item.name}: {len(data)} bytes exceed the {limit}-byte field limit")
            parts.append(struct.pack("<" + item.wire.prefix, len(data)))
            parts.append(data)
    return b"".join(parts)


def decode_payload(spec: MessageSpec, payload: bytes | memoryview, *, views: bool = False) -> Any:
    """Decode ``payload`` as a body of ``spec``; :class:`SchemaError` names the bad offset.

    With ``views`` a byte field is a read-only ``memoryview`` of ``payload`` instead of a
    copy (a stream block's samples: the reader that assembles them saves one copy).
    """
    if views and not isinstance(payload, memoryview):
        payload = memoryview(payload)
    values: list[Any] = []  # in field order, so the body is built positionally (hot path)
    n = len(payload)
    off = 0
    for item in spec._layout:
        if off == n:
            break  # older, shorter payload: the rest take their defaults
        if isinstance(item, _Group):
            if off + item.packer.size <= n:
                values.extend(item.packer.unpack_from(payload, off))
                off += item.packer.size
                continue
            for f in item.fields:  # a shorter payload may still end on a field boundary
                if off == n:
                    break
                size = f.wire.size
                if off + size > n:
                    raise SchemaError(f"{spec.name}.{f.name}: payload ends at offset {n} inside the field at offset {off}")
                values.append(struct.unpack_from("<" + f.wire.code, payload, off)[0])
                off += size
            continue
        psize = struct.calcsize(item.wire.prefix)
        if off + psize > n:
            raise SchemaError(f"{spec.name}.{item.name}: payload ends at offset {n} inside the length at offset {off}")
        (length,) = struct.unpack_from("<" + item.wire.prefix, payload, off)
        off += psize
        if off + length > n:
            raise SchemaError(
                f"{spec.name}.{item.name}: length {length} at offset {off - psize} runs past the payload end ({n})"
            )
        data = payload[off : off + length] if views and not item.wire.text else bytes(payload[off : off + length])
        off += length
        if item.wire.text:
            try:
                values.append(data.decode("utf-8"))
            except UnicodeDecodeError as exc:
                raise SchemaError(f"{spec.name}.{item.name}: invalid UTF-8 at offset {off - length + exc.start}") from None
        else:
            values.append(data)
    return spec.cls(*values)


def schema_description() -> list[dict[str, Any]]:
    """Every registered message, sorted by id and direction (canonical order)."""
    return [REGISTRY[k].describe() for k in sorted(REGISTRY)]


def schema_hash() -> int:
    """64-bit hash of the schema: first 8 bytes (little-endian) of SHA-256 of its canonical JSON."""
    text = json.dumps(schema_description(), separators=(",", ":"), sort_keys=True)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")
