"""Recover a truncated MCAP log (a run killed with SIGKILL, a full disk, a power cut).

:func:`recover` reads the file front to back with the streaming reader (which
needs no footer or index), keeps every schema, channel, metadata record,
attachment and every message of every *complete* chunk (checked against its
CRC), stops at the first incomplete record, and writes a new, indexed,
summarized file next to the damaged one. A chunk that fails its CRC (its
framing intact) is left out and reading goes on. The writer flushes a chunk at the end
of every segment, so what is lost is at most the segment under way.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from fel_mj.errors import LogFormatError
from fel_mj.record.checks import check_new_file_path

__all__ = ["RecoveryReport", "recover", "recovered_path"]


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover` did.

    Attributes
    ----------
    source, output : str
    chunks : int
        Complete chunks recovered.
    messages : int
        Messages recovered.
    metadata, attachments : int
        Metadata records and attachments recovered.
    truncated : bool
        True when the source ended inside a record (it had no valid footer).
    reason : str
        Why reading stopped ("end of file", or the error met).
    skipped_chunks : int
        Chunks that failed their CRC or decompression and were left out (reading went on after them).
    """

    source: str
    output: str
    chunks: int
    messages: int
    metadata: int
    attachments: int
    truncated: bool
    reason: str
    skipped_chunks: int = 0

    def summary_line(self) -> str:
        state = "truncated" if self.truncated else "complete"
        n = self.skipped_chunks
        skipped = f", {n} damaged chunk{'s' if n != 1 else ''} left out" if n else ""
        return (f"recovered {self.messages} messages in {self.chunks} chunks, {self.metadata} metadata records, "
                f"{self.attachments} attachments from {self.source} ({state}: {self.reason}{skipped}) "
                f"-> {self.output}")


def recovered_path(path: str) -> str:
    """``BROKEN.recovered.mcap`` (or ``.recovered-2.mcap``, ... if taken): never an existing file."""
    stem = path[:-5] if path.endswith(".mcap") else path
    out = f"{stem}.recovered.mcap"
    k = 2
    while os.path.exists(out):
        out = f"{stem}.recovered-{k}.mcap"
        k += 1
    return out


#: The largest record (a chunk compressed or inflated, an attachment) recovery reads: fel_mj's own
#: chunks are 128 KiB (:data:`fel_mj.record.mcap_writer.CHUNK_SIZE`); a larger one is skipped as damaged.
MAX_RECORD_BYTES = 256 * 2 ** 20


class _OverBudget(Exception):
    pass


def _bounded_chunk(chunk):
    """The chunk, refused (ValueError: skipped as damaged) when it declares more than :data:`MAX_RECORD_BYTES`;
    an LZ4 chunk is inflated here to at most what it declares (mcap's own reader does not bound LZ4)."""
    import dataclasses

    if chunk.uncompressed_size > MAX_RECORD_BYTES:
        raise ValueError(f"a chunk declares {chunk.uncompressed_size} bytes")
    if chunk.compression == "lz4":
        import lz4.frame

        d = lz4.frame.LZ4FrameDecompressor()
        data = d.decompress(chunk.data, max_length=chunk.uncompressed_size)
        if not d.eof or len(data) != chunk.uncompressed_size:
            raise ValueError("an LZ4 chunk inflates past what it declares")
        return dataclasses.replace(chunk, compression="", data=data)
    return chunk


def recover(path: str | os.PathLike[str], output: str | os.PathLike[str] | None = None, *,
            overwrite: bool = False, budget=None) -> RecoveryReport:
    """Write every complete chunk of a (possibly truncated) MCAP file to a new file.

    Parameters
    ----------
    path : path
        The damaged file.
    output : path, optional
        Where to write (must not exist unless ``overwrite``; never the damaged file itself);
        default :func:`recovered_path`.
    overwrite : bool
        Replace an existing output (atomically, once the recovered file is complete).
    budget : Budget, optional
        The memory bound of the messages kept until they are written (4096 MB by default).

    Returns
    -------
    RecoveryReport

    Raises
    ------
    LogFormatError
        Missing file, not an MCAP file, an existing output, or nothing to recover.
    ConfigError
        The output's folder does not exist or is not writable.
    """
    from mcap.records import Attachment, Channel, Chunk, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap.writer import CompressionType, Writer

    from fel_mj.record.mcap_reader import MCAP_MAGIC
    from fel_mj.record.mcap_writer import CHUNK_SIZE

    src = os.fspath(path)
    if not os.path.isfile(src):
        raise LogFormatError(f"{src}: no such file; expected an .mcap log to recover")
    with open(src, "rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise LogFormatError(f"{src} is not an MCAP file (no MCAP magic bytes); nothing to recover")
    out = os.fspath(output) if output is not None else recovered_path(src)
    check_new_file_path(out, "the output", may_exist=True)  # not a folder, its folder writable: before reading
    if os.path.lexists(out):
        if os.path.exists(out) and os.path.samefile(out, src):
            raise LogFormatError(f"{out} is the damaged log itself; recovery writes a new file beside it")
        if not overwrite:
            raise LogFormatError(f"{out} already exists; recovery never overwrites a file without --overwrite")
        from fel_mj.outfiles import check_output_file

        check_output_file(out, "the output", overwrite=True)  # a regular file (never a device or a FIFO)

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    metadata: list[Metadata] = []
    attachments: list[Attachment] = []
    header_library = "fel_mj recover"
    profile = ""
    n_chunks = 0
    n_skipped = 0
    truncated = True
    reason = "end of file"
    from fel_mj.arm.budget import Budget

    budget = Budget() if budget is None else budget
    held = 0  # bytes of message and attachment data kept in memory until the new file is written

    def keep(n: int) -> None:
        nonlocal held
        held += n
        if held > budget.memory_mb * 1e6:
            raise _OverBudget(f"{src}: recovery keeps the log's messages in memory and they pass the "
                              f"{budget.memory_mb:g} MB budget; recover a smaller log or raise the budget")

    with open(src, "rb") as f:
        # no record (a chunk, an attachment) larger than MAX_RECORD_BYTES is read, and no chunk is
        # inflated past what it declares (a decompression bomb): both end or skip, never exhaust memory
        reader = StreamReader(f, emit_chunks=True, record_size_limit=MAX_RECORD_BYTES)
        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    try:
                        inner = breakup_chunk(_bounded_chunk(rec), validate_crc=True)
                    except Exception:  # a damaged chunk whose framing is intact: skip it, read on
                        n_skipped += 1
                        continue
                    n_chunks += 1
                    for r in inner:
                        if isinstance(r, Schema):
                            schemas[r.id] = r
                        elif isinstance(r, Channel):
                            channels[r.id] = r
                        elif isinstance(r, Message):
                            keep(len(r.data))
                            messages.append(r)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    keep(len(rec.data))
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    metadata.append(rec)
                elif isinstance(rec, Attachment):
                    keep(len(rec.data))
                    attachments.append(rec)
                elif isinstance(rec, Footer):
                    truncated = False
                elif type(rec).__name__ == "Header":
                    profile = rec.profile
                    header_library = f"{rec.library} (recovered by fel_mj)"
        except _OverBudget as exc:
            raise LogFormatError(str(exc)) from None
        except Exception as exc:  # the first incomplete or damaged record ends the data
            from mcap.exceptions import EndOfFile

            if isinstance(exc, EndOfFile):
                reason = "the file ends inside a record, with no footer"
            else:
                reason = f"stopped at a damaged record ({type(exc).__name__}: {exc})"
    if not channels and not metadata and not attachments:
        raise LogFormatError(f"{src} holds no complete schema, channel, chunk or metadata record; nothing to recover")

    tmp = out + ".part"
    try:
        with open(tmp, "xb") as f:
            w = Writer(f, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
            w.start(profile=profile, library=header_library)
            schema_ids = {0: 0}
            for sid, s in sorted(schemas.items()):
                schema_ids[sid] = w.register_schema(s.name, s.encoding, s.data)
            channel_ids = {}
            for cid, c in sorted(channels.items()):
                if c.schema_id not in schema_ids:
                    continue
                channel_ids[cid] = w.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id],
                                                      dict(c.metadata))
            for md in metadata:
                w.add_metadata(md.name, dict(md.metadata))
            for a in attachments:
                w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
            kept = 0
            for m in sorted(messages, key=lambda m: m.log_time):
                if m.channel_id in channel_ids:
                    w.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
                    kept += 1
            w.finish()
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return RecoveryReport(source=src, output=out, chunks=n_chunks, messages=kept, metadata=len(metadata),
                          attachments=len(attachments), truncated=truncated, reason=reason,
                          skipped_chunks=n_skipped)
