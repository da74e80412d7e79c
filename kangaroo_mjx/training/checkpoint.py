"""Checkpoints of a training run: the whole ``TrainState`` and its metadata, in one file.

``save`` writes ``checkpoint.msgpack``: the leaves of the ``TrainState`` pytree (in
``jax.tree.flatten`` order, which covers MJX's data and Brax's state alike) and the metadata as
JSON text, in one ``flax.serialization`` msgpack blob, written to a temporary file and renamed
over the old one, so an interrupted write leaves the previous checkpoint whole.
``checkpoint.json`` next to it repeats the metadata for people (it is not read back). ``load``
restores the leaves into the structure of a template ``TrainState`` of the same configuration
(``PPOTrainer.init``), checking their number, shapes and dtypes, and refuses a checkpoint whose
configuration fingerprint differs, naming the settings that differ.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib

import flax.serialization
import jax
import jax.numpy as jnp

from kangaroo_mjx.results_io import json_text, write_json_atomic
from kangaroo_mjx.training.distributed import host_array, is_primary

STATE_FILE = "checkpoint.msgpack"
META_FILE = "checkpoint.json"


def _canonical(config: dict) -> str:
    return json.dumps(json.loads(json_text(config)), sort_keys=True)


def config_fingerprint(config: dict) -> str:
    """sha256 (16 hex digits) of a configuration dict, independent of key order."""
    return hashlib.sha256(_canonical(config).encode()).hexdigest()[:16]


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def config_differences(a: dict, b: dict) -> list[str]:
    """``key: a -> b`` for every dotted key whose value differs between two configs."""
    fa, fb = _flat(json.loads(json_text(a))), _flat(json.loads(json_text(b)))
    return [f"{k}: {fa.get(k, '<absent>')!r} -> {fb.get(k, '<absent>')!r}"
            for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]


def save(run_dir, state, meta: dict) -> pathlib.Path:
    """Write ``state`` (a TrainState) and ``meta`` (JSON-serialisable, with ``config``)
    atomically to ``run_dir``; returns the checkpoint file.

    With several processes (``distributed``) every process must call it: the sharded leaves
    are gathered on every process, and process 0 alone writes the files.
    """
    run_dir = pathlib.Path(run_dir)
    leaves = [host_array(x) for x in jax.tree.leaves(state)]
    path = run_dir / STATE_FILE
    if not is_primary():
        return path
    run_dir.mkdir(parents=True, exist_ok=True)
    blob = flax.serialization.msgpack_serialize(
        {"leaves": {f"{k:06d}": x for k, x in enumerate(leaves)}, "meta": json_text(meta)})
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path)
    write_json_atomic(run_dir / META_FILE, meta)
    return path


def exists(run_dir) -> bool:
    """Whether ``run_dir`` holds a checkpoint."""
    return (pathlib.Path(run_dir) / STATE_FILE).is_file()


def check_config(run_dir, config: dict) -> dict:
    """The checkpoint's metadata, after checking that it was written with ``config`` (cheap:
    nothing but the file is read, so a mismatch is refused before a run is built).

    Raises:
      FileNotFoundError: if ``run_dir`` holds no checkpoint.
      ValueError: if the configurations differ (the message lists the differing settings).
    """
    path = pathlib.Path(run_dir) / STATE_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint in {run_dir} ({STATE_FILE} missing)")
    meta = json.loads(flax.serialization.msgpack_restore(path.read_bytes())["meta"])
    _check(run_dir, meta, config)
    return meta


def _check(run_dir, meta, config):
    if config_fingerprint(meta["config"]) != config_fingerprint(config):
        diff = config_differences(meta["config"], config)
        raise ValueError(f"the checkpoint in {run_dir} was written with another configuration; "
                         f"resume it with the same settings. Differences (checkpoint -> now): "
                         + "; ".join(diff))


def load(run_dir, template, config: dict):
    """(state restored into ``template``, metadata) from ``run_dir``.

    Raises:
      FileNotFoundError: if ``run_dir`` holds no checkpoint.
      ValueError: if the checkpoint's configuration differs from ``config`` (the message lists
        the differing settings), or its arrays do not fit the template.
    """
    path = pathlib.Path(run_dir) / STATE_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint in {run_dir} ({STATE_FILE} missing)")
    blob = flax.serialization.msgpack_restore(path.read_bytes())
    meta = json.loads(blob["meta"])
    _check(run_dir, meta, config)
    ref, treedef = jax.tree.flatten(template)
    leaves = [blob["leaves"][k] for k in sorted(blob["leaves"])]
    if len(leaves) != len(ref):
        raise ValueError(f"the checkpoint in {run_dir} holds {len(leaves)} arrays, this run's "
                         f"state has {len(ref)}")
    for k, (a, r) in enumerate(zip(leaves, ref, strict=True)):
        r = jnp.asarray(r)  # JAX's dtype of the leaf (a Python float is float32 without x64)
        if a.shape != r.shape or a.dtype != r.dtype:
            raise ValueError(f"the checkpoint in {run_dir} does not fit this run's state: array "
                             f"{k} is {a.shape} {a.dtype}, expected {r.shape} {r.dtype}")
    return jax.tree.unflatten(treedef, [jnp.asarray(a) for a in leaves]), meta
