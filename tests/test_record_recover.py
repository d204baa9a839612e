"""Nothing lost: SIGKILL leaves recoverable chunks, SIGTERM a finished file; bad input is one line, exit 2."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from fel_mj.errors import LogFormatError
from fel_mj.record import schemas
from fel_mj.record.mcap_reader import read_run
from fel_mj.record.recover import recover

import _fake_run as fr

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
N_STEPS = 1500


def start_fake_run(run_dir, hang_after, trials=3):
    proc = subprocess.Popen([sys.executable, os.path.join(HERE, "_fake_run.py"), str(run_dir), "--trials", str(trials),
                             "--steps", str(N_STEPS), "--hang-after", str(hang_after)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    lines = []
    for line in proc.stdout:  # wait until the writer has flushed hang_after segments
        lines.append(line.strip())
        if line.strip() == "HANGING":
            break
    assert lines[-1] == "HANGING", (lines, proc.stderr.read())
    assert lines[:-1] == [f"SEGMENT {k}" for k in range(hang_after)]
    return proc


def test_sigkill_every_flushed_segment_is_recovered(tmp_path):
    proc = start_fake_run(tmp_path, hang_after=3)
    proc.kill()  # SIGKILL: no handler runs, the footer is never written
    proc.wait(timeout=10)
    path = tmp_path / "run.mcap"
    with pytest.raises(LogFormatError, match="fel-mj recover"):
        read_run(path)
    out = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "recover_mcap.py"), str(path)],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    rec_path = tmp_path / "run.recovered.mcap"
    assert out.stdout.startswith("recovered ") and str(rec_path) in out.stdout
    log = read_run(rec_path)  # a valid, indexed file with a summary
    expected = fr.make_segments(3, N_STEPS, rng=0)[:3]  # the child's segments 0, 1, 2
    assert [(s.index, s.phase) for s in log.segments] == [(s.index, s.phase) for s in expected]
    for seg, got in zip(expected, log.segments):
        for name in schemas.SEGMENT_ARRAYS:
            np.testing.assert_array_equal(got.arrays[name], getattr(seg, name))
    stride = log.meta["view_stride"]
    n_rows = sum(len(np.unique(np.r_[np.arange(0, s.n_steps, stride), s.n_steps - 1])) for s in expected)
    assert log.message_counts["/joint_states"] == log.message_counts["/tf"] == n_rows
    assert log.run_end is None  # the run never ended
    assert log.model_xml is not None and log.meta["seed"] == 7
    assert len([e for e in log.events if " done:" in e.message]) == 2  # trials 0 and 1 were complete
    # never overwrite: a second recovery gets a new name
    again = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "recover_mcap.py"), str(path)],
                           capture_output=True, text=True, cwd=REPO)
    assert again.returncode == 0 and (tmp_path / "run.recovered-2.mcap").exists()


def test_sigterm_leaves_a_finished_file_with_an_error_event(tmp_path):
    proc = start_fake_run(tmp_path, hang_after=2)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 1 and "FINISHED WITH ERROR" in out, err
    log = read_run(tmp_path / "run.mcap")  # the seekable reader: footer and summary are there
    assert len(log.segments) == 2
    assert log.run_end["status"] == "error" and "terminated by signal 15" in log.run_end["error"]
    assert log.events[-1].level == "error" and "terminated by signal 15" in log.events[-1].message


def test_cut_anywhere_recovers_only_whole_chunks(tmp_path):
    from mcap.reader import make_reader

    os.makedirs(tmp_path / "full")
    segs = fr.make_segments(2, 1000, rng=1)
    from fel_mj.record.mcap_writer import McapRunWriter

    full = tmp_path / "full" / "run.mcap"
    fr.play([McapRunWriter(full)], fr.make_info(str(tmp_path / "full")), segs)
    data = full.read_bytes()
    with open(full, "rb") as f:
        original = {(c.topic, m.log_time, bytes(m.data)) for _, c, m in make_reader(f).iter_messages()}
    for frac in (0.3, 0.55, 0.8, 0.97):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[: int(frac * len(data))])
        rep = recover(cut)
        assert rep.truncated and rep.chunks >= 1
        with open(rep.output, "rb") as f:
            got = [(c.topic, m.log_time, bytes(m.data)) for _, c, m in make_reader(f).iter_messages()]
        assert len(got) == rep.messages and set(got) <= original
    # a complete file recovers completely
    rep = recover(full)
    assert not rep.truncated and rep.messages == len(original)


def _script_main(name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_script_{name}", os.path.join(REPO, "scripts", f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


def _foreign_mcap(path):
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        w.add_message(w.register_channel("/x", "json", sid), 0, b"{}", 0)
        w.finish()


def test_replay_rejects_bad_logs_in_one_line(tmp_path, capsys):
    txt = tmp_path / "notes.txt"
    txt.write_text("not a log")
    foreign = tmp_path / "foreign.mcap"
    _foreign_mcap(foreign)
    os.makedirs(tmp_path / "r")
    from fel_mj.record.mcap_writer import McapRunWriter

    good = tmp_path / "r" / "run.mcap"
    fr.play([McapRunWriter(good)], fr.make_info(str(tmp_path / "r")), fr.make_segments(1, 300, rng=0))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:-100])
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(_flip_inside_a_chunk(good))
    cases = ((tmp_path / "missing.mcap", "no such file"), (txt, "is not an MCAP file"),
             (foreign, "not a fel_mj run log"), (cut, "truncated"), (tmp_path, "is not a file"),
             (damaged, "damaged chunk"))
    main = _script_main("replay")
    for arg, msg in cases:
        assert main([str(arg), "--save-rrd", str(tmp_path / "x.rrd")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and msg in err, (arg, err)
    assert main([str(damaged), "--save-rrd", str(tmp_path / "x.rrd")]) == 2
    assert "fel-mj recover" in capsys.readouterr().err  # names the way out
    # bad options on a good log: one line each, checked before any sink opens
    closed = _closed_port()
    options = ((["--save-rrd", "/nonexistent/dir/a.rrd"], "the folder /nonexistent/dir does not exist"),
               (["--save-rrd", str(tmp_path)], "is a folder"),
               (["--connect", "http://127.0.0.1:1"], "is not a Rerun viewer URL"),
               (["--connect", f"rerun+http://127.0.0.1:{closed}/proxy"], "no Rerun viewer is listening"),
               (["--view-rate", "nan", "--save-rrd", str(tmp_path / "x.rrd")], "--view-rate must be a rate >= 0"),
               (["--view-rate", "-3", "--save-rrd", str(tmp_path / "x.rrd")], "--view-rate must be a rate >= 0"),
               (["--view-rate", "inf", "--save-rrd", str(tmp_path / "x.rrd")], "--view-rate must be a rate >= 0"))
    for opt, msg in options:
        assert main([str(good), *opt]) == 2, opt
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and msg in err, (opt, err)
    assert main([str(cut), "--save-rrd", str(tmp_path / "x.rrd")]) == 2
    assert "fel-mj recover" in capsys.readouterr().err  # the truncated log names the way out
    assert not (tmp_path / "x.rrd").exists() and not (tmp_path / "x.rrd.part").exists()
    # and as a real process: one line on stderr, exit status 2, no traceback
    out = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "replay.py"), str(foreign)],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "Traceback" not in out.stderr


def _closed_port():
    import socket

    with socket.socket() as s:  # bound, never listening, then closed
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _flip_inside_a_chunk(path, offset_in_chunk=None):
    """The bytes of ``path`` with one byte flipped in its middle chunk (default: inside the compressed records)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    victim = s.chunk_indexes[len(s.chunk_indexes) // 2]
    data = bytearray(open(path, "rb").read())
    at = victim.chunk_start_offset + (victim.chunk_length - 20 if offset_in_chunk is None else offset_in_chunk)
    data[at] ^= 0xFF
    return bytes(data)


def test_recover_script_rejects_bad_input_in_one_line(tmp_path, capsys):
    txt = tmp_path / "notes.txt"
    txt.write_text("not a log")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"\x89MCAP0\r\n")
    main = _script_main("recover_mcap")
    for arg, msg in ((tmp_path / "missing.mcap", "no such file"), (txt, "is not an MCAP file"),
                     (empty, "nothing to recover")):
        assert main([str(arg)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and msg in err, (arg, err)
    out = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "recover_mcap.py"), str(txt)],
                         capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "Traceback" not in out.stderr
    assert not (tmp_path / "empty.recovered.mcap").exists()
    # an output in a folder that does not exist, or a folder: one line, before anything is read
    os.makedirs(tmp_path / "r")
    from fel_mj.record.mcap_writer import McapRunWriter

    good = tmp_path / "r" / "run.mcap"
    fr.play([McapRunWriter(good)], fr.make_info(str(tmp_path / "r")), fr.make_segments(1, 300, rng=0))
    for out_path, msg in ((tmp_path / "nope" / "x.mcap", "does not exist"), (tmp_path / "r", "is a folder")):
        assert main([str(good), "-o", str(out_path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and msg in err, err
    assert not (tmp_path / "nope").exists()


def test_recover_refuses_an_existing_output(tmp_path):
    os.makedirs(tmp_path / "r")
    from fel_mj.record.mcap_writer import McapRunWriter

    p = tmp_path / "r" / "run.mcap"
    fr.play([McapRunWriter(p)], fr.make_info(str(tmp_path / "r")), fr.make_segments(1, 300, rng=0))
    (tmp_path / "taken.mcap").write_bytes(b"keep")
    with pytest.raises(LogFormatError, match="already exists"):
        recover(p, tmp_path / "taken.mcap")
    assert (tmp_path / "taken.mcap").read_bytes() == b"keep"


#: Offset of ``uncompressed_crc`` in a Chunk record: opcode (1) + length (8) + start, end time and
#: uncompressed size (3 x 8) (MCAP spec, Chunk record).
CRC_OFFSET = 1 + 8 + 3 * 8


@pytest.mark.parametrize("where", ["records", "crc"])
def test_a_damaged_chunk_in_the_middle_is_left_out(tmp_path, where):
    """A chunk failing decompression or its CRC is skipped; the chunks after it are still recovered.

    ``records``: a byte of the compressed records (ZSTD itself notices); ``crc``: a byte of the
    chunk's ``uncompressed_crc`` (the records decompress fine: only the CRC check can tell).
    """
    from mcap.reader import make_reader
    from mcap.records import Chunk
    from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

    from fel_mj.record.mcap_writer import McapRunWriter

    os.makedirs(tmp_path / "r")
    full = tmp_path / "r" / "run.mcap"
    fr.play([McapRunWriter(full)], fr.make_info(str(tmp_path / "r")), fr.make_segments(3, 800, rng=2))
    with open(full, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        original = [(c.topic, m.log_time, bytes(m.data)) for _, c, m in r.iter_messages()]
    victim = s.chunk_indexes[len(s.chunk_indexes) // 2]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(_flip_inside_a_chunk(full, CRC_OFFSET if where == "crc" else None))
    if where == "crc":  # the damage is invisible without the CRC check, and caught with it
        with open(bad, "rb") as f:
            chunk = [c for c in StreamReader(f, emit_chunks=True).records
                     if isinstance(c, Chunk) and c.message_start_time == victim.message_start_time][0]
        breakup_chunk(chunk, validate_crc=False)
        with pytest.raises(CRCValidationError):
            breakup_chunk(chunk, validate_crc=True)
    with pytest.raises(LogFormatError, match="damaged chunk.*fel-mj recover"):
        read_run(bad)  # the reader checks CRCs too: never a silently wrong number
    rep = recover(bad)
    assert rep.skipped_chunks == 1 and rep.chunks == len(s.chunk_indexes) - 1
    assert not rep.truncated  # reading went on to the footer
    with open(rep.output, "rb") as f:
        got = {(c.topic, m.log_time, bytes(m.data)) for _, c, m in make_reader(f).iter_messages()}
    lost = [x for x in original if x not in got]
    assert lost and all(victim.message_start_time <= t <= victim.message_end_time for _, t, _ in lost)
    assert got <= set(original) and "1 damaged chunk left out" in rep.summary_line()
