"""Summarise an MCAP file with the MCAP project's own reader (the `mcap`
package), for tests/tests/foxglove.rs: this project's reader plays no part.

Prints one JSON object: the summary's channels (topic, message encoding,
schema name and encoding, message count from the statistics and as counted
by reading every message), the first and last log times, the metadata
records by name, and the last /idleness document.
"""

import json
import sys

from mcap.reader import make_reader


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise SystemExit(f"{path}: no summary or statistics (not finished?)")
        stats = summary.statistics
        counted = {}
        last_idleness = None
        for schema, channel, message in reader.iter_messages():
            counted[channel.topic] = counted.get(channel.topic, 0) + 1
            if channel.topic == "/idleness":
                last_idleness = json.loads(message.data)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    channels = []
    for cid, ch in sorted(summary.channels.items()):
        schema = summary.schemas.get(ch.schema_id)
        channels.append(
            {
                "topic": ch.topic,
                "message_encoding": ch.message_encoding,
                "schema_name": schema.name if schema else None,
                "schema_encoding": schema.encoding if schema else None,
                "count": stats.channel_message_counts.get(cid, 0),
                "counted": counted.get(ch.topic, 0),
            }
        )
    print(
        json.dumps(
            {
                "channels": channels,
                "message_count": stats.message_count,
                "chunk_count": stats.chunk_count,
                "compression": sorted({c.compression for c in summary.chunk_indexes}),
                "start_ns": stats.message_start_time,
                "end_ns": stats.message_end_time,
                "metadata": metadata,
                "last_idleness": last_idleness,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
