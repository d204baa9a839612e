"""Issue 18, through the console command where a user meets it: the checked learner contract
(``fel-mj write --controller file.py:Class``), summaries that survive NaN, bounded parameter files
(``--load-params``) and log attachments, crafted logs in ``fel-mj replay``, and truncated-log messages
that name ``fel-mj recover``."""

import io
import json
import pathlib
import resource
import shutil
import struct
import subprocess
import sys
import textwrap
import time
import zlib

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]

LEARNERS = textwrap.dedent('''
    import numpy as np
    from fel_mj.arm.learners import Learner

    class Base(Learner):
        def param_shapes(self):
            return {"theta": (2,)}
        def u_ff(self, k):
            return self.p["theta"]
        def learn(self, k, u_fb):
            pass

    class RetFloat(Base):
        name = "ret-float"
        def u_ff(self, k):
            return 0.0

    class RetNone(Base):
        name = "ret-none"
        def u_ff(self, k):
            return None

    class RetStr(Base):
        name = "ret-str"
        def u_ff(self, k):
            return "ab"

    class Ret5(Base):
        name = "ret-5"
        def u_ff(self, k):
            return np.zeros(5)

    class Ret5Offline(Ret5):  # a trial-wise learner: the loop calls u_ff itself, not u_ff_learn
        name = "ret-5-offline"
        online = False

    class RetComplex(Base):
        name = "ret-complex"
        def u_ff(self, k):
            return np.array([[1j, 0.0]])

    class RetOne(Base):  # (2,) for one arm is the documented (n_arms, 2) without its axis: accepted
        name = "ret-one"
        def u_ff(self, k):
            return np.full(2, 0.01)

    class BadPrepare(Base):
        name = "bad-prepare"
        def prepare(self, reference, *, learn):
            super().prepare(reference, learn=learn)
            return None

    class BadPlan(Base):
        name = "bad-plan"
        def static_plan(self):
            return np.zeros(3)

    class BadState(Base):
        name = "bad-state"
        online = False
        def end_trial(self, signals):
            self.p["theta"] = "oops"

    class NegShapes(Base):
        name = "neg-shapes"
        def param_shapes(self):
            return {"theta": (-2,)}

    class BadOptions(Base):
        name = "bad-options"
        def options(self):
            return {"f": object()}

    class Exit0(Base):
        name = "exit0"
        def u_ff(self, k):
            if k == 5:
                raise SystemExit(0)
            return self.p["theta"]

    class OwnBug(Base):
        name = "own-bug"
        def u_ff(self, k):
            if k == 5:
                raise ZeroDivisionError("the user's own bug")
            return self.p["theta"]

    class LaterNone(Base):  # right on the first step (the one checked), None from step 3 on
        name = "later-none"
        def u_ff(self, k):
            return self.p["theta"] if k < 3 else None

    class InitExit(Base):
        name = "init-exit"
        def __init__(self, **kw):
            raise SystemExit(0)

    class SummaryBlocked(Base):  # takes summary.json's place in the run folder, then diverges
        name = "summary-blocked"
        def learn(self, k, u_fb):
            if k == 100:
                import glob, os
                for d in glob.glob(os.path.join(os.environ["FEL_TEST_OUT"], "*")):
                    os.makedirs(os.path.join(d, "summary.json"))
                self.p["theta"][:] = np.nan

    class NanTheta(Base):
        name = "nan-theta"
        def learn(self, k, u_fb):
            if k == 100:
                self.p["theta"][:] = np.nan
''')


def _fel_mj():
    exe = shutil.which("fel-mj", path=str(pathlib.Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "fel_mj"]


def _run(args, cwd, timeout=180):
    return subprocess.run(_fel_mj() + [str(a) for a in args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd)


@pytest.fixture(scope="module")
def learners(tmp_path_factory):
    path = tmp_path_factory.mktemp("learners") / "bad_learners.py"
    path.write_text(LEARNERS)
    return path


def _write(learners, cls, out, *extra):
    return _run(["write", "1", "--duration", "1", "--trials", "2", "--no-baselines", "--quiet", "--out-dir", out,
                 "--controller", f"{learners}:{cls}", *extra], out.parent)


def _summary(out):
    found = list(out.glob("*/summary.json"))
    assert len(found) == 1, f"one summary expected in {out}, found {found}"
    return json.loads(found[0].read_text())


# ---------------------------------------------------------------------- 1. the learner contract

@pytest.mark.parametrize("cls, hook, got, hardware", [
    ("RetFloat", "u_ff(k)", "got a float", "ideal"),
    ("RetNone", "u_ff(k)", "got None", "ideal"),
    ("RetStr", "u_ff(k)", "got the str 'ab'", "ideal"),
    ("Ret5", "u_ff(k)", "shape (5,)", "ideal"),
    ("Ret5Offline", "u_ff(k)", "shape (5,)", "ideal"),
    ("RetComplex", "u_ff(k)", "complex128", "ideal"),
    ("Ret5", "u_ff(k)", "shape (5,)", "desktop"),      # the engine's path (a profile with per-step stages)
    ("RetFloat", "u_ff(k)", "got a float", "desktop"),  # a float would broadcast silently into the buffer
    ("BadPrepare", "prepare()", "got None", "ideal"),
    ("BadPlan", "static_plan()", "shape (3,)", "desktop"),
    ("BadState", "its parameter 'theta' must stay a float array", "the str 'oops'", "ideal"),
])
def test_a_broken_contract_is_one_line_with_its_own_exit_and_the_summary_says_where(tmp_path, learners, cls,
                                                                                       hook, got, hardware):
    out = tmp_path / "logs"
    r = _write(learners, cls, out, "--hardware", hardware)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 5, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("fel-mj write: error: learner ") and hook in lines[0] and got in lines[0]
    assert "must" in lines[0]  # what was expected
    doc = _summary(out)
    assert doc["status"].startswith("stopped: LearnerError")
    where = doc["stopped_at"]
    assert where["trial"] == 1 and where["phase"] == "write" and where["learner"]
    if hook == "u_ff(k)":
        assert where["hook"] == "u_ff" and where["step"] == 0  # checked on the segment's first step


def test_a_later_step_that_breaks_the_contract_is_a_learner_error_not_a_traceback(tmp_path, learners):
    out = tmp_path / "logs"
    r = _write(learners, "LaterNone", out)
    assert r.returncode == 5 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "learner later-none: u_ff(k) must return a float array of shape (1, 2) on every step" in r.stderr
    assert _summary(out)["stopped_at"]["step"] == 3


def test_systemexit_on_import_or_in_the_constructor_is_not_exit_0(tmp_path, learners):
    r = _write(learners, "InitExit", tmp_path / "logs")
    assert r.returncode == 5 and "learner init-exit: its constructor or options() raised SystemExit(0)" in r.stderr
    f = tmp_path / "exits.py"
    f.write_text("import sys\nsys.exit(0)\n")
    r = _run(["write", "1", "--controller", f"{f}:X", "--out-dir", tmp_path / "logs"], tmp_path)
    assert r.returncode == 2 and "called sys.exit(0)" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())


def test_a_learner_returning_one_arms_row_without_its_axis_still_runs(tmp_path, learners):
    out = tmp_path / "logs"
    r = _write(learners, "RetOne", out)
    assert r.returncode == 0, r.stderr
    assert _summary(out)["status"] == "complete"


@pytest.mark.parametrize("cls, name, hook", [("NegShapes", "neg-shapes", "param_shapes()"),
                                             ("BadOptions", "bad-options", "options()")])
def test_a_broken_declaration_is_refused_before_any_file(tmp_path, learners, cls, name, hook):
    out = tmp_path / "logs"
    r = _write(learners, cls, out)
    assert r.returncode == 5 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"error: learner {name}: {hook}" in r.stderr
    assert not out.exists() or not any(out.iterdir())  # nothing written: validated before the run folder


def test_systemexit_0_inside_u_ff_does_not_exit_0(tmp_path, learners):
    out = tmp_path / "logs"
    r = _write(learners, "Exit0", out)
    assert r.returncode == 5, (r.returncode, r.stderr)
    assert "SystemExit(0)" in r.stderr and "u_ff" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    doc = _summary(out)
    assert doc["status"].startswith("stopped: LearnerError")
    assert doc["stopped_at"]["hook"] == "u_ff" and doc["stopped_at"]["step"] == 5


def test_a_learners_own_exception_keeps_its_traceback_and_the_summary_says_where(tmp_path, learners):
    out = tmp_path / "logs"
    r = _write(learners, "OwnBug", out)
    assert r.returncode == 1
    assert "Traceback" in r.stderr and str(learners) in r.stderr  # the user's own file, in the traceback
    assert "ZeroDivisionError: the user's own bug" in r.stderr
    assert "the run stopped in own-bug.u_ff() in the write segment of trial 1 at step 5" in r.stderr
    doc = _summary(out)
    assert doc["status"] == "stopped: ZeroDivisionError: the user's own bug"
    assert doc["stopped_at"] == {"learner": "own-bug", "hook": "u_ff", "trial": 1, "phase": "write", "step": 5,
                                 "t": pytest.approx(0.005)}


def test_the_contract_costs_no_check_per_step():
    """The checked hooks are used on a segment's first step only: the fast path's loop binds the learner's
    own u_ff for the other steps, and the engine's group hook replaces itself after one call."""
    from fel_mj.arm.engine import Group, _first_hook
    from fel_mj.arm.learners import make_learner

    L = make_learner("mimo-fel")
    L.reset(1e-3)
    g = Group(slice(0, 1), L)
    g.hook = _first_hook(g)
    from fel_mj.arm.references import character_reference

    L.prepare(character_reference("1", duration=0.5), learn=False)
    first = g.hook
    g.hook(0)
    assert g.hook is not first and g.hook == L.u_ff  # the learner's own bound method from now on


# ---------------------------------------------------------------------- 2. summaries always written

def test_a_learner_whose_theta_goes_nan_leaves_a_summary_with_nulls_and_a_note(tmp_path, learners):
    out = tmp_path / "logs"
    r = _write(learners, "NanTheta", out)
    assert r.returncode == 3, r.stderr
    assert "the log and summary hold everything up to the trip" in r.stderr
    doc = _summary(out)
    assert doc["status"].startswith("diverged")
    assert "trials[0].param_norm" in doc["non_finite"]
    assert doc["trials"][0]["param_norm"] is None
    assert doc["stopped_at"]["trial"] == 1


def test_a_summary_that_cannot_be_written_is_said_on_the_command_line(tmp_path, learners):
    import os

    out = tmp_path / "logs"
    r = subprocess.run(_fel_mj() + ["write", "1", "--duration", "1", "--trials", "2", "--no-baselines", "--quiet",
                                    "--out-dir", str(out), "--controller", f"{learners}:SummaryBlocked"],
                       capture_output=True, text=True, timeout=180, cwd=tmp_path,
                       env={**os.environ, "FEL_TEST_OUT": str(out)})
    assert r.returncode == 3, r.stderr
    assert "could not be written" in r.stderr and "summary.json" in r.stderr
    assert "the summary could not be written" in r.stderr  # not "the log and summary hold everything"
    assert "the log and summary hold" not in r.stderr


def test_a_profile_with_noise_1e300_leaves_a_summary(tmp_path):
    # 1e300 itself is now refused when the profile is validated (tests/test_outputs.py): the largest
    # noise a profile takes (pi rad) still drives the run to the supervisor, and the summary is whole
    profile = tmp_path / "huge.toml"
    profile.write_text('name = "huge-noise"\nnoise_std = 3.14\n')
    out = tmp_path / "logs"
    r = _run(["write", "1", "--duration", "1", "--trials", "2", "--no-baselines", "--quiet", "--out-dir", out,
              "--hardware", profile], tmp_path)
    assert r.returncode == 3, r.stderr
    doc = _summary(out)
    assert doc["status"].startswith("diverged")
    json.dumps(doc, allow_nan=False)  # strict JSON


def test_write_json_atomic_writes_non_finite_values_as_null_with_a_note(tmp_path):
    from fel_mj.runs import write_json_atomic

    p = write_json_atomic(tmp_path / "s.json", {"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": np.float64("-inf")},
                                                "e": np.array([np.nan, 2.0]), "ok": 3.5})
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    doc = json.loads(text)
    assert doc["a"] is None and doc["b"] == [1.0, None] and doc["c"]["d"] is None and doc["e"] == [None, 2.0]
    assert doc["ok"] == 3.5
    assert doc["non_finite"] == ["a", "b[1]", "c.d", "e[0]"]


def test_a_summary_that_cannot_be_written_is_reported_on_stderr(tmp_path, capsys):
    from fel_mj.arm.outputs import SummaryWriter

    from fel_mj.errors import DivergedError

    w = SummaryWriter(tmp_path / "gone" / "summary.json", baselines={}, seed=None)
    w.on_run_end(None, None)  # the run went well: run_task raises w.error (one line on the command line)
    assert w.error is not None and capsys.readouterr().err == ""
    w.on_run_end(None, DivergedError("pen error", 0))  # the run's own error goes up: this one is said here
    err = capsys.readouterr().err
    assert "could not be written" in err and "summary.json" in err


# ---------------------------------------------------------------------- 3. bounded parameter files

def _npy(a) -> bytes:
    b = io.BytesIO()
    np.save(b, a, allow_pickle=True)
    return b.getvalue()


def _zip(path, entries):
    """A zip written by hand: ``entries`` are (name, method, crc, compressed bytes, size); 0 stored, 8 deflated."""
    with open(path, "wb") as f:
        central = b""
        for name, method, crc, data, size in entries:
            off = f.tell()
            n = name.encode()
            f.write(struct.pack("<4s5H3L2H", b"PK\x03\x04", 20, 0, method, 0, 0x21, crc, len(data), size, len(n), 0))
            f.write(n)
            f.write(data)
            central += struct.pack("<4s6H3L5H2L", b"PK\x01\x02", 20, 20, 0, method, 0, 0x21, crc, len(data), size,
                                   len(n), 0, 0, 0, 0, 0, off) + n
        start = f.tell()
        f.write(central)
        f.write(struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, len(entries), len(entries), len(central), start, 0))


def _bomb(path, meta_npy: bytes, key: str, gib: int = 3):
    """A real decompression bomb: ``key`` is ``gib`` GiB of float64 zeros, deflated to a few MB (full-flush
    deflate blocks of zeros repeat byte for byte, so it is built without compressing gigabytes)."""
    from numpy.lib import format as npf

    n = gib * 2 ** 30 // 8
    head = io.BytesIO()
    npf.write_array_header_1_0(head, {"descr": "<f8", "fortran_order": False, "shape": (n,)})
    head = head.getvalue()
    chunk = bytes(2 ** 24)
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    first = c.compress(head) + c.flush(zlib.Z_FULL_FLUSH)
    block = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    body = first + block * (n * 8 // len(chunk)) + zlib.compressobj(9, zlib.DEFLATED, -15).flush()
    crc = zlib.crc32(head)
    for _ in range(n * 8 // len(chunk)):
        crc = zlib.crc32(chunk, crc)
    meta = [("__meta__.npy", 0, zlib.crc32(meta_npy), meta_npy, len(meta_npy))] if meta_npy is not None else []
    _zip(path, [*meta, (f"{key}.npy", 8, crc, body, len(head) + n * 8)])


@pytest.fixture(scope="module")
def params_files(tmp_path_factory):
    """A real regressor-fel parameter file, and crafted ones made from it."""
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.params import save_params

    d = tmp_path_factory.mktemp("params")
    L = make_learner("regressor-fel")
    L.p["theta"][:] = 0.01
    ok = save_params(d / "ok.npz", L)
    with np.load(ok) as z:
        arrs = {k: z[k] for k in z.files}
    meta = json.loads(str(arrs["__meta__"]))
    theta = arrs["theta"]

    def variant(name, **entries):
        np.savez(d / f"{name}.npz", **{**arrs, **entries})
        return d / f"{name}.npz"

    files = {
        "ok": ok,
        "strings": variant("strings", theta=np.array(["x"] * theta.size).reshape(theta.shape)),
        "complex": variant("complex", theta=theta + 1j),
        "structure": variant("structure", __meta__=np.array(json.dumps({**meta, "structure": [1, 2]}))),
        "trials": variant("trials", __meta__=np.array(json.dumps({**meta, "trials_learned": "many"}))),
        "garbage": d / "garbage.npz",
        "object": d / "object.npz",
        "bomb": d / "bomb.npz",
        "liar": d / "liar.npz",
    }
    files["garbage"].write_bytes(b"PK\x03\x04 this is no zip")
    meta_npy = _npy(arrs["__meta__"])
    obj = _npy(np.array([object(), 1], dtype=object))
    _zip(files["object"], [("__meta__.npy", 0, zlib.crc32(meta_npy), meta_npy, len(meta_npy)),
                           ("theta.npy", 0, zlib.crc32(obj), obj, len(obj))])
    _bomb(files["bomb"], meta_npy, "theta")
    # what a log attaches: the arrays alone (no __meta__)
    _bomb(d / "bomb-attachment.npz", None, "theta")
    files["bomb-attachment"] = d / "bomb-attachment.npz"
    files["object-attachment"] = d / "object-attachment.npz"
    _zip(files["object-attachment"], [("theta.npy", 0, zlib.crc32(obj), obj, len(obj))])
    # the right shape in its header, but 3 GiB declared in the archive: refused by the sizes, nothing inflated
    good = _npy(theta)
    liar = good + bytes(2 ** 20)
    _zip(files["liar"], [("__meta__.npy", 0, zlib.crc32(meta_npy), meta_npy, len(meta_npy)),
                         ("theta.npy", 0, zlib.crc32(liar), liar, len(liar))])
    return files, theta.shape


@pytest.mark.parametrize("case, match", [
    ("strings", "parameter 'theta' holds strings"),
    ("complex", "holds complex: the imaginary part would be dropped"),
    ("object", "holds Python objects"),
    ("structure", "'structure' must be a JSON object"),
    ("trials", "'trials_learned' must be an integer >= 0"),
    ("garbage", "is not a fel_mj parameter file (.npz"),
    ("liar", "its header says"),
    ("bomb", "the learner's is"),
])
def test_write_load_params_refuses_a_crafted_file_in_one_line(tmp_path, params_files, case, match):
    files, shape = params_files
    t0 = time.perf_counter()
    r = _run(["write", "1", "--duration", "1", "--trials", "1", "--no-baselines", "--quiet", "--no-mcap",
              "--controller", "regressor-fel", "--load-params", files[case], "--out-dir", tmp_path / "logs"],
             tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and match in lines[0], r.stderr
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())
    if case == "bomb":
        assert files["bomb"].stat().st_size < 4 * 2 ** 20  # a 3 MB file of 3 GiB zeros
        assert time.perf_counter() - t0 < 60
        # the children's peak memory: far from the 3 GiB the archive would inflate to
        assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss < 1.5 * 2 ** 20  # [KiB]


def test_a_sweeps_load_params_axis_refuses_the_bomb_in_one_line(tmp_path, params_files):
    files, _shape = params_files
    r = _run(["sweep", "--grid", "controller=regressor-fel", "--grid", f"load_params={files['bomb']}",
              "--grid", "trials=1", "--out", tmp_path / "sweep"], tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "parameter 'theta' has shape (402653184,)" in lines[0], r.stderr
    assert not (tmp_path / "sweep").exists()


def test_a_good_file_still_loads_and_the_bound_reads_nothing_outside_the_headers(params_files):
    from fel_mj.arm.learners import make_learner
    from fel_mj.arm.params import load_into, read_npz
    from fel_mj.errors import ParameterError

    files, shape = params_files
    L = make_learner("regressor-fel")
    load_into(L, files["ok"])
    assert np.all(L.p["theta"] == 0.01)
    with pytest.raises(ParameterError, match="would take .* MB unpacked"):  # no expected shapes: the size bound
        read_npz(files["bomb"], what="bomb", meta=True)


# ---------------------------------------------------------------------- 4. crafted logs in replay

def _rewrite(src, dst, attachments=None, metadata=None):
    """A copy of a log through the mcap library, with attachments (None: dropped) and metadata entries replaced."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    attachments, metadata = attachments or {}, metadata or {}
    with open(src, "rb") as f, open(dst, "wb") as g:
        r = make_reader(f)
        h = r.get_header()
        w = Writer(g, compression=CompressionType.ZSTD)
        w.start(h.profile, h.library)
        s = r.get_summary()
        sids = {sc.id: w.register_schema(sc.name, sc.encoding, sc.data) for sc in s.schemas.values()}
        cids = {ch.id: w.register_channel(ch.topic, ch.message_encoding, sids.get(ch.schema_id, 0), dict(ch.metadata))
                for ch in s.channels.values()}
        for _sc, ch, m in r.iter_messages(log_time_order=False):
            w.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
        for a in r.iter_attachments():
            data = attachments.get(a.name, a.data)
            if data is not None:
                w.add_attachment(a.log_time, a.create_time, a.name, a.media_type, data)
        for m in r.iter_metadata():
            w.add_metadata(m.name, {**dict(m.metadata), **metadata.get(m.name, {})})
        w.finish()


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    r = _run(["write", "1", "--duration", "1", "--trials", "1", "--no-baselines", "--quiet", "--controller",
              "regressor-fel", "--out-dir", d / "logs"], d)
    assert r.returncode == 0, r.stderr
    (log,) = (d / "logs").glob("*/run.mcap")
    return log


def _xml():
    return (REPO / "models" / "twolink.xml").read_bytes()


@pytest.mark.parametrize("case, change, match", [
    ("garbage-params", {"attachments": {"params.npz": b"not a zip at all"}}, "its params.npz attachment is not"),
    ("object-params", {"attachments": {"params.npz": "object"}}, "holds Python objects"),
    ("bomb-params", {"attachments": {"params.npz": "bomb"}}, "parameter 'theta' has shape (402653184,), the learner's is"),
    ("bad-mjcf", {"attachments": {"twolink.xml": b"<mujoco><worldbody><body"}}, "is not well-formed XML"),
    ("include-mjcf", {"attachments": {"twolink.xml": "include"}}, "may not read other files"),
    ("mesh-mjcf", {"attachments": {"twolink.xml": "mesh"}}, "may not read other files"),
    ("view-stride-0", {"metadata": {"fel_mj": {"view_stride": "0"}}}, "view_stride = '0'; expected an integer >= 1"),
    ("dt-0", {"metadata": {"fel_mj": {"dt": "0"}}}, "dt = '0'; expected a finite number > 0"),
    ("both-0", {"metadata": {"fel_mj": {"dt": "0", "view_stride": "0"}}}, "expected"),
    ("trials-json", {"attachments": {"trials.json": b"{nope"}}, "trials.json attachment is not"),
    ("config", {"metadata": {"config": {"json": "[1, 2"}}}, "its config record is not a JSON object"),
])
def test_replay_of_a_crafted_log_is_one_line_exit_2_and_writes_nothing(tmp_path, run_log, params_files, case,
                                                                          change, match):
    files, _shape = params_files
    att = dict(change.get("attachments", {}))
    for name, v in att.items():
        if v == "object":
            att[name] = files["object-attachment"].read_bytes()
        elif v == "bomb":
            att[name] = files["bomb-attachment"].read_bytes()
        elif v == "include":
            att[name] = _xml().replace(b"<worldbody>", b'<include file="/etc/passwd"/><worldbody>', 1)
        elif v == "mesh":
            att[name] = _xml().replace(b"<worldbody>", b'<asset><mesh name="m" file="/tmp/x.stl"/></asset><worldbody>', 1)
    crafted = tmp_path / f"{case}.mcap"
    _rewrite(run_log, crafted, attachments=att, metadata=change.get("metadata"))
    out = tmp_path / "out.rrd"
    r = _run(["replay", crafted, "--save-rrd", out], tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and match in lines[0], r.stderr
    assert lines[0].startswith("fel-mj replay: error: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == [crafted.name]  # nothing written


def test_replay_of_the_untouched_copy_still_works(tmp_path, run_log):
    crafted = tmp_path / "copy.mcap"
    _rewrite(run_log, crafted)
    r = _run(["replay", crafted, "--save-rrd", tmp_path / "out.rrd"], tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out.rrd").stat().st_size > 0


# ---------------------------------------------------------------------- 5. truncated logs name fel-mj recover

def test_a_truncated_log_names_fel_mj_recover(tmp_path, run_log):
    from fel_mj.errors import LogFormatError
    from fel_mj.record import read_run

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run_log.read_bytes()[: run_log.stat().st_size // 2])
    r = _run(["replay", cut, "--save-rrd", tmp_path / "out.rrd"], tmp_path)
    assert r.returncode == 2 and f"fel-mj recover {cut}" in r.stderr and "recover_mcap" not in r.stderr
    with pytest.raises(LogFormatError, match="fel-mj recover") as e:
        read_run(cut)
    assert "recover_mcap" not in str(e.value)
    from fel_mj.errors import DiskFullError

    assert "fel-mj recover" in DiskFullError.__doc__ and "recover_mcap" not in DiskFullError.__doc__
