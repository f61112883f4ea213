#!/usr/bin/env python3
"""Writes the mcap target's seed corpus from a real recording (`raco-cli eval --record`).

A whole recording is hundreds of KB, too big for libFuzzer to mutate usefully, and its chunks are
zstd-compressed with CRCs, so nearly every mutation stops at the decompressor or the checksum.
The seeds keep the channels and schemas the reader needs (`/episode`, the trajectory channels)
for the first two episodes and are written three ways with the `mcap` package: chunked
uncompressed, chunked zstd, and without chunks (messages straight in the data section).

    raco-cli eval --embedded-scale 0.01 --split val_seen --record /tmp/a.mcap
    python3 fuzz/make_mcap_seeds.py /tmp/a.mcap fuzz/corpus/mcap
"""
import json
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

KEEP_PREFIXES = ("/episode", "/trajectory/")


def main(src: str, out_dir: str, episodes: int = 2) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        kept = []
        infos = 0
        end_ns = None
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if not channel.topic.startswith(KEEP_PREFIXES):
                continue
            if channel.topic == "/episode":
                infos += 1
                if infos > episodes:
                    end_ns = message.log_time
                    break
            kept.append((schema, channel, message))
        if end_ns is not None:
            kept = [k for k in kept if k[2].log_time < end_ns]
    assert summary is not None
    variants = {
        "chunked_none.mcap": dict(compression=CompressionType.NONE),
        "chunked_zstd.mcap": dict(compression=CompressionType.ZSTD),
        "unchunked.mcap": dict(compression=CompressionType.NONE, use_chunking=False),
    }
    for name, opts in variants.items():
        with open(out / name, "wb") as f:
            w = Writer(f, **opts)
            w.start(profile="", library="fuzz/make_mcap_seeds.py")
            schema_ids, channel_ids = {}, {}
            for schema, channel, message in kept:
                if schema.id not in schema_ids:
                    schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                if channel.id not in channel_ids:
                    channel_ids[channel.id] = w.register_channel(
                        channel.topic, channel.message_encoding, schema_ids[schema.id], dict(channel.metadata))
                w.add_message(channel_ids[channel.id], message.log_time, message.data,
                              message.publish_time, message.sequence)
            for mname, md in metadata:
                w.add_metadata(mname, md)
            w.finish()
        print(f"{name}: {(out / name).stat().st_size} bytes, {len(kept)} messages")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
