"""Traced programs kept between runs of a command (`jax.export`).

JAX's persistent compilation cache (`cli.use_compilation_cache`) keeps what XLA
compiled, but a new process must still trace the Python function to find its program.
A command that calls one fixed program, like `contforce model`, calls it through
`cached_call`: the first run exports the traced program (StableHLO, `jax.export`)
beside JAX's persistent compilation cache (`<cache>/exported/`), a later run with the
same structure deserialises it and calls it, tracing nothing (and XLA's compile of it
is then a hit in the persistent cache). Files of superseded sources are not removed
(tens of kB each).

A program's file is named by a digest of everything it depends on: the name, the
source of every contforce module, the JAX and jaxlib versions, the precision, the
backend and its device count, the arguments' tree, shapes and dtypes and their
non-array (static) leaves. An edited contforce, another JAX or another robot
structure makes a new file; nothing stale is ever loaded. Where the static leaves
cannot be named reproducibly (an object known only by its address) or the program
cannot be exported, the function is called directly.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import equinox as eqx
import jax

from .cli import compilation_cache_dir


@functools.cache
def _source_digest() -> str:
    """A digest of every contforce module's source (an edit makes another key)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _static_name(leaf: Any) -> str | None:
    """A reproducible name for a non-array leaf, or None where there is none."""
    module, qualname = getattr(leaf, "__module__", None), getattr(leaf, "__qualname__", None)
    if callable(leaf) and module in sys.modules and qualname:
        found = sys.modules[module]
        for part in qualname.split("."):
            found = getattr(found, part, None)
        if found is leaf:  # a module-level function: its name is the function
            return f"{module}.{qualname}"
    text = repr(leaf)
    return None if " at 0x" in text else text


def directory() -> Path | None:
    """Where the programs are kept: `exported/` in JAX's persistent compilation cache;
    None without one (none set for JAX, or `CONTFORCE_COMPILATION_CACHE=0`)."""
    base = jax.config.jax_compilation_cache_dir
    if not base or compilation_cache_dir() is None:
        return None
    return Path(base) / "exported"


def program_key(name: str, args: tuple) -> str | None:
    """The digest that names `name`'s program for `args`; None if it cannot be named."""
    import jaxlib

    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, tree = jax.tree.flatten(dynamic)
    statics = [_static_name(leaf) for leaf in jax.tree.leaves(static)]
    if any(s is None for s in statics):
        return None
    parts = (
        name, _source_digest(), jax.__version__, jaxlib.__version__, bool(jax.config.jax_enable_x64),
        jax.default_backend(), jax.device_count(), str(tree), str(jax.tree.structure(static)), statics,
        [(tuple(leaf.shape), str(leaf.dtype)) for leaf in leaves],
    )
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:40]


def cached_call(name: str, fn: Callable, *args: Any) -> Any:
    """`fn(*args)`, its traced program kept between runs (see the module docstring).

    `fn` must be pure and return a tuple of arrays; `args` may hold any pytrees (robots,
    solver settings), whose arrays become the program's inputs and whose other leaves
    are part of its key. Without a persistent compilation cache (none set for JAX, or
`CONTFORCE_COMPILATION_CACHE=0`) this is `fn(*args)`.
    """
    base = directory()
    key = program_key(name, args) if base else None
    if key is None:
        return fn(*args)
    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, tree = jax.tree.flatten(dynamic)
    path = base / f"{name}-{key}.jaxexport"
    try:
        exported = jax.export.deserialize(bytearray(path.read_bytes()))
    except (OSError, ValueError):
        exported = None
    if exported is None:

        def flat(*flat_leaves):
            return fn(*eqx.combine(jax.tree.unflatten(tree, flat_leaves), static))

        try:
            exported = jax.export.export(jax.jit(flat))(
                *(jax.ShapeDtypeStruct(leaf.shape, leaf.dtype) for leaf in leaves))
            data = exported.serialize()
        except (ValueError, TypeError, NotImplementedError, ImportError):  # not exportable
            return fn(*args)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=path.parent, delete=False) as f:
                f.write(data)
            os.replace(f.name, path)  # atomic: a concurrent run reads a whole file or none
        except OSError:
            pass  # an unwritable cache: this run still works, the next one traces again
    return exported.call(*leaves)
