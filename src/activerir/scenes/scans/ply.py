"""Stanford PLY files read and written with numpy: ASCII, binary little- and big-endian.

Scans carry what we need in extra properties that generic mesh loaders drop or rename: a
per-vertex ``label`` (ScanNet), a per-face ``category_id`` (Matterport3D segmentations) or
``object_id`` (Replica), so the file is read element by element into named arrays. A list
property (``vertex_indices``) becomes a (N, K) array when every row has K entries (the usual
case, and fast), else a list of rows. Every malformed file is a ValueError naming the file and
what is wrong (empty, no header, truncated, a type PLY does not have).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from activerir.io import atomic_path

#: PLY scalar type names (both spellings) -> numpy type codes (byte order added per file)
_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
          "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
          "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
          "float64": "f8"}
_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
          "f4": "float", "f8": "double"}


@dataclass(frozen=True)
class _Property:
    name: str
    dtype: str  # numpy code without byte order
    count_dtype: str | None = None  # set for a list property


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    properties: tuple[_Property, ...]


def _header(path: Path, data: bytes) -> tuple[str, list[_Element], int]:
    if not data:
        raise ValueError(f"PLY file {path} is empty")
    if not data.startswith(b"ply"):
        raise ValueError(f"{path} is not a PLY file (it does not start with 'ply')")
    end = data.find(b"end_header")
    if end < 0:
        raise ValueError(f"PLY file {path} has no 'end_header' line: the header is cut short")
    body = data.index(b"\n", end) + 1 if b"\n" in data[end:] else len(data)
    fmt = ""
    elements: list[_Element] = []
    props: list[_Property] = []
    for raw in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        tok = raw.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            fmt = tok[1] if len(tok) > 1 else ""
        elif tok[0] == "element":
            if elements or props:
                elements[-1:] = [_Element(elements[-1].name, elements[-1].count, tuple(props))]
            if len(tok) != 3 or not tok[2].isdigit():
                raise ValueError(f"PLY file {path}: bad header line {raw.strip()!r}")
            elements.append(_Element(tok[1], int(tok[2]), ()))
            props = []
        elif tok[0] == "property":
            if not elements:
                raise ValueError(f"PLY file {path}: property before any element")
            try:
                if tok[1] == "list":
                    props.append(_Property(tok[4], _TYPES[tok[3]], _TYPES[tok[2]]))
                else:
                    props.append(_Property(tok[2], _TYPES[tok[1]]))
            except (KeyError, IndexError):
                raise ValueError(f"PLY file {path}: bad property line {raw.strip()!r} (types: "
                                 f"{', '.join(sorted(set(_TYPES)))})") from None
    if elements:
        elements[-1] = _Element(elements[-1].name, elements[-1].count, tuple(props))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ValueError(f"PLY file {path}: unknown format {fmt!r} (ascii, binary_little_endian "
                         "or binary_big_endian)")
    return fmt, elements, body


def read_ply(path: str | Path) -> dict[str, dict[str, Any]]:
    """Every element of a PLY file: element name -> property name -> array.

    Raises:
        FileNotFoundError: no such file.
        ValueError: empty, not PLY, or cut short (the message names the file and element).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no PLY file at {path}")
    data = path.read_bytes()
    fmt, elements, at = _header(path, data)
    out: dict[str, dict[str, Any]] = {}
    if fmt == "ascii":
        tokens = data[at:].split()
        pos = 0
        for el in elements:
            out[el.name], pos = _ascii_element(path, el, tokens, pos)
        return out
    order = "<" if fmt == "binary_little_endian" else ">"
    for el in elements:
        out[el.name], at = _binary_element(path, el, data, at, order)
    return out


def _short(path: Path, el: _Element) -> ValueError:
    return ValueError(f"PLY file {path} ends before its {el.count} {el.name} records: the file "
                      f"is cut short or its header is wrong")


def _binary_element(path: Path, el: _Element, data: bytes, at: int, order: str
                    ) -> tuple[dict[str, Any], int]:
    if not any(p.count_dtype for p in el.properties):
        dt = np.dtype([(p.name, order + p.dtype) for p in el.properties])
        if at + dt.itemsize * el.count > len(data):
            raise _short(path, el)
        rec = np.frombuffer(data, dt, el.count, at)
        return {p.name: rec[p.name].copy() for p in el.properties}, at + dt.itemsize * el.count
    if el.count == 0:
        return {p.name: np.zeros((0, 0) if p.count_dtype else 0, p.dtype)
                for p in el.properties}, at
    # Try the common case: every list has the length of the first record's.
    fields, first = [], at
    for p in el.properties:
        if p.count_dtype:
            cdt = np.dtype(order + p.count_dtype)
            if first + cdt.itemsize > len(data):
                raise _short(path, el)
            k = int(np.frombuffer(data, cdt, 1, first)[0])
            fields += [(p.name + "#n", cdt), (p.name, np.dtype(order + p.dtype), (k,))]
            first += cdt.itemsize + k * np.dtype(p.dtype).itemsize
        else:
            fields.append((p.name, np.dtype(order + p.dtype)))
            first += np.dtype(p.dtype).itemsize
    dt = np.dtype(fields)
    if at + dt.itemsize * el.count <= len(data):
        rec = np.frombuffer(data, dt, el.count, at)
        lists = [p for p in el.properties if p.count_dtype]
        if all((rec[p.name + "#n"] == rec[p.name].shape[1]).all() for p in lists):
            return {p.name: rec[p.name].copy() for p in el.properties}, at + dt.itemsize * el.count
    return _binary_rows(path, el, data, at, order)


def _binary_rows(path: Path, el: _Element, data: bytes, at: int, order: str
                 ) -> tuple[dict[str, Any], int]:
    """Record by record, for lists of varying length (slow, rare)."""
    cols: dict[str, list[Any]] = {p.name: [] for p in el.properties}
    for _ in range(el.count):
        for p in el.properties:
            if p.count_dtype:
                cdt = np.dtype(order + p.count_dtype)
                if at + cdt.itemsize > len(data):
                    raise _short(path, el)
                k = int(np.frombuffer(data, cdt, 1, at)[0])
                at += cdt.itemsize
                vdt = np.dtype(order + p.dtype)
                if at + k * vdt.itemsize > len(data):
                    raise _short(path, el)
                cols[p.name].append(np.frombuffer(data, vdt, k, at).copy())
                at += k * vdt.itemsize
            else:
                vdt = np.dtype(order + p.dtype)
                if at + vdt.itemsize > len(data):
                    raise _short(path, el)
                cols[p.name].append(np.frombuffer(data, vdt, 1, at)[0])
                at += vdt.itemsize
    return {p.name: cols[p.name] if p.count_dtype else np.asarray(cols[p.name], p.dtype)
            for p in el.properties}, at


def _ascii_element(path: Path, el: _Element, tokens: list[bytes], pos: int
                   ) -> tuple[dict[str, Any], int]:
    cols: dict[str, list[Any]] = {p.name: [] for p in el.properties}
    try:
        if not any(p.count_dtype for p in el.properties):
            n = len(el.properties) * el.count
            if pos + n > len(tokens):
                raise _short(path, el)
            table = np.asarray(tokens[pos:pos + n], dtype=np.float64).reshape(el.count, -1)
            return ({p.name: table[:, i].astype(p.dtype) for i, p in enumerate(el.properties)},
                    pos + n)
        for _ in range(el.count):
            for p in el.properties:
                if pos >= len(tokens):
                    raise _short(path, el)
                if p.count_dtype:
                    k = int(tokens[pos])
                    if pos + 1 + k > len(tokens):
                        raise _short(path, el)
                    cols[p.name].append(np.asarray(tokens[pos + 1:pos + 1 + k], np.float64))
                    pos += 1 + k
                else:
                    cols[p.name].append(float(tokens[pos]))
                    pos += 1
    except ValueError as exc:
        if "PLY file" in str(exc):
            raise
        raise ValueError(f"PLY file {path}: a {el.name} record is not numbers ({exc})") from None
    out: dict[str, Any] = {}
    for p in el.properties:
        rows = cols[p.name]
        if not p.count_dtype:
            out[p.name] = np.asarray(rows).astype(p.dtype)
        elif rows and len({len(r) for r in rows}) == 1:
            out[p.name] = np.asarray(rows).astype(p.dtype)
        else:
            out[p.name] = [r.astype(p.dtype) for r in rows]
    return out, pos


def faces_of(path: str | Path, face: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The face element's polygons as triangles (T, 3), fanned from each polygon's first
    vertex, and the index of the polygon each triangle came from (T,)."""
    key = next((k for k in ("vertex_indices", "vertex_index") if k in face), None)
    if key is None:
        raise ValueError(f"PLY file {path}: its face element has no vertex_indices property "
                         f"(it has {', '.join(face) or 'none'})")
    polys = face[key]
    rows = [np.asarray(polys)] if isinstance(polys, np.ndarray) else [np.asarray(p) for p in polys]
    if isinstance(polys, np.ndarray):
        poly = rows[0].astype(np.int64).reshape(len(rows[0]), -1)
        k = poly.shape[1]
        if k < 3:
            raise ValueError(f"PLY file {path}: faces of {k} vertices; polygons need 3 or more")
        tris = np.concatenate([poly[:, [0, i, i + 1]] for i in range(1, k - 1)])
        src = np.tile(np.arange(len(poly)), k - 2)
        order = np.argsort(src, kind="stable")
        return tris[order], src[order]
    tris_l, src_l = [], []
    for i, p in enumerate(rows):
        if len(p) < 3:
            raise ValueError(f"PLY file {path}: face {i} has {len(p)} vertices; polygons need 3 "
                             "or more")
        for j in range(1, len(p) - 1):
            tris_l.append([p[0], p[j], p[j + 1]])
            src_l.append(i)
    return np.asarray(tris_l, np.int64).reshape(-1, 3), np.asarray(src_l, np.int64)


def write_ply(path: str | Path, vertex: dict[str, np.ndarray], face: dict[str, np.ndarray],
              *, binary: bool = True) -> Path:
    """Write a PLY file (atomically): ``vertex`` and ``face`` map property names to arrays of
    one row per element; ``face["vertex_indices"]`` is (F, K) and becomes a list property."""
    path = Path(path)
    nv = len(next(iter(vertex.values())))
    nf = len(face["vertex_indices"])
    head = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
            "comment written by activerir", f"element vertex {nv}"]
    vcols = [(k, np.asarray(v)) for k, v in vertex.items()]
    head += [f"property {_NAMES[v.dtype.str[1:]]} {k}" for k, v in vcols]
    head.append(f"element face {nf}")
    fcols = [(k, np.asarray(v)) for k, v in face.items()]
    for k, v in fcols:
        if k == "vertex_indices":
            head.append(f"property list uchar {_NAMES[v.dtype.str[1:]]} vertex_indices")
        else:
            head.append(f"property {_NAMES[v.dtype.str[1:]]} {k}")
    head.append("end_header")
    header = ("\n".join(head) + "\n").encode("ascii")

    def table(cols: list[tuple[str, np.ndarray]], n: int) -> bytes:
        fields = []
        for k, v in cols:
            if k == "vertex_indices":
                fields += [("n", "u1"), (k, "<" + v.dtype.str[1:], (v.shape[1],))]
            else:
                fields.append((k, "<" + v.dtype.str[1:]))
        rec = np.zeros(n, np.dtype(fields))
        for k, v in cols:
            rec[k] = v
            if k == "vertex_indices":
                rec["n"] = v.shape[1]
        if binary:
            return rec.tobytes()
        parts = []
        for k, v in cols:
            v2 = v.reshape(n, -1)
            if k == "vertex_indices":
                parts.append(np.full((n, 1), v2.shape[1]).astype(str))
            parts.append(v2.astype(str))
        rows = np.concatenate(parts, axis=1) if parts else np.zeros((n, 0), str)
        return "".join(" ".join(r) + "\n" for r in rows).encode("ascii")

    with atomic_path(path, suffix=".ply") as tmp:
        tmp.write_bytes(header + table(vcols, nv) + table(fcols, nf))
    return path
