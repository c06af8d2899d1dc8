"""The on-disk store of a sweep: one Parquet file per chunk and the manifest naming the sweep."""

from __future__ import annotations

import json
import os
from pathlib import Path

from formation_lib._array import publish_mode


def _chunk_path(store: Path, index: int) -> Path:
    return store / f"chunk-{index:06d}.parquet"


def _open_store(store: Path, manifest: dict) -> set[int]:
    """Check (or write) the manifest; the chunks already stored for this fingerprint."""

    store.mkdir(parents=True, exist_ok=True)
    path = store / "_manifest.json"
    chunks = sorted(store.glob("chunk-*.parquet"))
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("fingerprint") != manifest["fingerprint"]:
            raise ValueError(
                f"store = {str(store)!r} holds another sweep (fingerprint "
                f"{str(old.get('fingerprint'))[:12]}, {old.get('n_points')} points, "
                f"{old.get('n_chunks')} chunks, columns {old.get('columns')}, chunk_size "
                f"{old.get('chunk_size')}, engine {old.get('engine')!r}, measure "
                f"{old.get('measure')}); this sweep is {manifest['fingerprint'][:12]} "
                f"({manifest['n_points']} points, {manifest['n_chunks']} chunks, columns "
                f"{manifest['columns']}, chunk_size {manifest['chunk_size']}, engine "
                f"{manifest['engine']!r}, measure {manifest['measure']}). store accepts an "
                "empty or new folder, or the folder of the same sweep to resume it")
    else:
        if chunks:
            raise ValueError(f"store = {str(store)!r} holds chunk files but no _manifest.json; "
                             "store accepts an empty or new folder, or a folder written by "
                             "sweep() for the same grid")
        import tempfile

        fd, tmp = tempfile.mkstemp(prefix=".manifest.", suffix=".tmp", dir=store)
        with os.fdopen(fd, "w") as fh:
            json.dump(manifest, fh, indent=1, sort_keys=True)
        publish_mode(tmp)
        os.replace(tmp, path)
    done = set()
    for p in chunks:
        try:
            index = int(p.stem.split("-")[1])
        except (IndexError, ValueError):
            continue
        if index < manifest["n_chunks"]:
            done.add(index)
    return done


def _write_chunk(store: Path, index: int, frame, fingerprint: str) -> None:
    import tempfile

    import pyarrow as pa
    import pyarrow.parquet as pq


    table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"formation_lib.studies.sweep"] = json.dumps({"fingerprint": fingerprint,
                                               "chunk": index}).encode()
    table = table.replace_schema_metadata(meta)
    fd, tmp = tempfile.mkstemp(prefix=f".chunk-{index:06d}.", suffix=".tmp", dir=store)
    os.close(fd)
    try:
        pq.write_table(table, tmp)
        publish_mode(tmp)
        os.replace(tmp, _chunk_path(store, index))
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _read_chunk(store: Path, index: int, fingerprint: str):
    import pyarrow.parquet as pq

    path = _chunk_path(store, index)
    table = pq.read_table(path)
    meta = json.loads((table.schema.metadata or {}).get(b"formation_lib.studies.sweep", b"{}"))
    if meta.get("fingerprint") != fingerprint or meta.get("chunk") != index:
        raise ValueError(f"store file {str(path)!r} was written by another sweep (its "
                         f"fingerprint {str(meta.get('fingerprint'))[:12]}, this sweep "
                         f"{fingerprint[:12]}); store accepts the folder of the same sweep")
    return table.to_pandas()
