"""Hostile traces and names (issue 28, classes 10 and 13).

A byte flipped inside a real trace's compressed chunk made ``minisim inspect`` and ``minisim
plot`` die with a ZstdError traceback: now both read every intact chunk, show it, and warn in one
line on stderr which chunk is damaged (its byte offset and the span of the run it covers),
exit 0. A trace they cannot read at all (cut short, its summary or footer damaged) is one
message pointing at ``minisim recover``, exit 2. A scenario whose non-ASCII ``name`` makes a
default file name the file system's encoding cannot hold (``LC_ALL=C``) is refused before the
run, exit 2 and nothing written, where the trace's writing process used to die.
"""

from __future__ import annotations

import io
import json
import os
import random
import struct
import subprocess
import sys
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from conftest import LOCKDOWN, run_minisim
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import ReadDataStream, breakup_chunk

from minisim.cli.common import named_in_utf8
from minisim.report.run_picture import PlotError, from_trace
from minisim.trace.inspect import InspectError, inspect_trace

#: A 6-hour trace flushed every hour: a chunk per simulated hour and lane.
RUN = ("--duration", "6h", "--set", "trace.flush_every=1h", "--quiet")


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """A real trace of ``minisim run`` and its chunks: ``(bytes, [(chunk index, messages in
    it, where its compressed data starts)], the run's start in ns)``."""
    folder = tmp_path_factory.mktemp("hostile-traces")
    p = run_minisim("run", LOCKDOWN, *RUN, "--out", folder / "t.mcap", cwd=folder)
    assert p.returncode == 0, p.stderr
    path = folder / "t.mcap"
    data = path.read_bytes()
    with path.open("rb") as f:  # the mcap library's own reader finds the chunks
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = next(dict(m.metadata) for m in reader.iter_metadata() if m.name == "minisim")
    assert meta["start"] == "2020-09-14T08:00:00"
    t0 = 1600070400 * 10**9  # 2020-09-14 08:00 UTC
    chunks = []
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        at = index.chunk_start_offset
        record = data[at + 9 : at + index.chunk_length]
        chunk = Chunk.read(ReadDataStream(io.BytesIO(record)))
        count = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
        chunks.append((index, count, at + index.chunk_length - index.compressed_size))
    assert len(chunks) >= 5 and all(c[0].compression == "zstd" for c in chunks)
    assert sum(c[1] for c in chunks) == summary.statistics.message_count
    return data, chunks, t0


def _flipped(data: bytes, spot: int, mask: int = 0x5A) -> bytes:
    damaged = bytearray(data)
    damaged[spot] ^= mask
    return bytes(damaged)


def _since(ns: int) -> str:
    seconds = ns // 10**9
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def _warning(p: subprocess.CompletedProcess) -> str:
    """The one line of stderr, a warning; no traceback."""
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: "), p.stderr
    return lines[0]


def _assert_drawn(png: Path) -> None:
    pixels = matplotlib.image.imread(png)
    assert pixels.shape[0] > 800 and pixels.shape[1] > 800
    assert pixels[..., :3].mean(axis=2).std() > 0.1  # lines, bands and a table


@pytest.mark.slow
def test_a_damaged_chunk_is_named_and_the_rest_of_the_trace_still_shown(trace, tmp_path):
    data, chunks, t0 = trace
    # The third hour's chunk of the lossless topics (the lanes' other chunks are small).
    third = [c for c in chunks if c[0].message_start_time - t0 == 2 * 3600 * 10**9]
    index, lost, start = max(third, key=lambda c: c[0].uncompressed_size)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(_flipped(data, start + index.compressed_size // 2))
    total = sum(c[1] for c in chunks)
    where = f"the chunk at byte {index.chunk_start_offset}"
    span = f"({_since(index.message_start_time - t0)} to {_since(index.message_end_time - t0)}"
    assert span == "(2:00:00 to 3:00:00"  # the chunk of the third hour

    p = run_minisim("inspect", bad, cwd=tmp_path)
    assert p.returncode == 0
    line = _warning(p)
    assert f"{where} {span} into the run) is damaged (" in line
    assert f"{lost} of {total} messages unread" in line
    assert f"`minisim recover {bad}`" in line
    # What was readable: the topics with what each lost, the behaviours and the policies.
    assert f"{total - lost} messages read, {lost} unread (damaged)" in p.stdout
    assert "unread" in p.stdout.split("Topics")[1].splitlines()[2]
    assert "Behaviours run" in p.stdout and "agreement with the paper" in p.stdout

    png = tmp_path / "bad.png"
    p = run_minisim("plot", bad, "--out", png, cwd=tmp_path)
    assert p.returncode == 0 and p.stdout.strip() == f"plot: {png}"
    line = _warning(p)
    assert f"{where} {span} into the run) is damaged (" in line
    _assert_drawn(png)

    # The picture: the damaged hour has no wellbeing and is marked; every other hour is the
    # undamaged trace's.
    whole = tmp_path / "whole.mcap"
    whole.write_bytes(data)
    good, damaged = from_trace(whole), from_trace(bad)
    assert good.gaps == () and good.warning == ""
    assert damaged.gaps == ((7200.0, 10800.0),) and damaged.warning in line
    a, b = good.robots["robot"], damaged.robots["robot"]
    assert b["wellbeing"]["mean"][2] is None and a["wellbeing"]["mean"][2] is not None
    for hour in (0, 4, 5):
        for key in ("mean", "min", "max"):
            assert b["wellbeing"][key][hour] == a["wellbeing"][key][hour], (hour, key)
        assert b["failures"][hour] == a["failures"][hour]
    assert b["failures"][2] == 0 < a["failures"][2]
    assert damaged.policies == good.policies  # the last Q table is in an intact chunk


@pytest.mark.slow
def test_every_flipped_byte_of_a_compressed_chunk_is_found_never_a_traceback(trace, tmp_path):
    data, chunks, t0 = trace
    rng = random.Random(28)
    bad = tmp_path / "flip.mcap"
    for n, (index, lost, start) in enumerate(chunks):
        for _ in range(2 if n % 2 else 8):  # in-process: many flips, every chunk
            spot = rng.randrange(start, start + index.compressed_size)
            bad.write_bytes(_flipped(data, spot, 1 << rng.randrange(8)))
            info = inspect_trace(bad)
            assert f"the chunk at byte {index.chunk_start_offset} (" in info["warning"]
            assert sum(info["unread"].values()) == lost
            picture = from_trace(bad)
            assert picture.gaps == (
                ((index.message_start_time - t0) / 1e9, (index.message_end_time - t0) / 1e9),
            )
    # Through the commands: a flip in the first, the middle and the last chunk.
    for n in (0, len(chunks) // 2, len(chunks) - 1):
        index, _, start = chunks[n]
        bad.write_bytes(_flipped(data, start + 3 * index.compressed_size // 4))
        for args in (("inspect", bad), ("plot", bad, "--out", tmp_path / f"{n}.png")):
            p = run_minisim(*args, cwd=tmp_path)
            assert p.returncode == 0, p.stderr
            assert f"the chunk at byte {index.chunk_start_offset} (" in _warning(p)
        _assert_drawn(tmp_path / f"{n}.png")


def _damaged_kinds(data: bytes, chunks: list) -> dict[str, bytes]:
    """The damage test_recover_damaged.py plants, on a finished trace."""
    footer = len(data) - 8 - 29  # the footer record, then the closing magic
    summary_start = struct.unpack_from("<Q", data, footer + 9)[0]
    first = chunks[0][0].chunk_start_offset
    return {
        "cut in half": data[: len(data) // 2],
        "cut in a chunk": data[: first + 100],
        "cut in the footer": data[: footer + 15],
        "a damaged summary": _flipped(data, summary_start + 40),
        "a damaged footer": _flipped(data, footer + 12),
        "a damaged closing magic": _flipped(data, len(data) - 3),
        # a chunk's CRC field (0: the zstd frame's checksum guards it) now disagrees
        "a bad chunk CRC": _flipped(data, first + 9 + 24, 0x01),
        "a damaged chunk length": _flipped(data, first + 3),
    }


@pytest.mark.slow
def test_other_damage_is_one_message_never_a_traceback(trace, tmp_path):
    data, chunks, _ = trace
    for kind, content in _damaged_kinds(data, chunks).items():
        bad = tmp_path / "damaged.mcap"
        bad.write_bytes(content)
        for args in (("inspect", bad), ("plot", bad, "--out", tmp_path / "d.png")):
            p = run_minisim(*args, cwd=tmp_path)
            assert "Traceback" not in p.stderr, (kind, p.stderr)
            assert len(p.stderr.splitlines()) == 1, (kind, p.stderr)
            if kind.startswith("a bad chunk") or kind.startswith("a damaged chunk"):
                # the summary indexes the other chunks: they are read and shown
                assert p.returncode == 0, (kind, p.stderr)
                at = chunks[0][0].chunk_start_offset
                assert p.stderr.startswith(f"warning: {bad}: the chunk at byte {at} (0:00:00 to")
                assert p.stdout
            else:
                assert p.returncode == 2, (kind, p.stderr)
                assert p.stderr.startswith(f"error: {bad}: cannot read the trace: "), p.stderr
                assert f"`minisim recover {bad}`" in p.stderr and p.stdout == ""
        assert (tmp_path / "d.png").exists() == (p.returncode == 0), kind
        (tmp_path / "d.png").unlink(missing_ok=True)


@pytest.mark.slow
def test_recover_rebuilds_a_damaged_summary_and_says_so(trace, tmp_path):
    data, chunks, _ = trace
    bad = tmp_path / "summary.mcap"
    bad.write_bytes(_damaged_kinds(data, chunks)["a damaged summary"])
    p = run_minisim("recover", bad, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "its summary section is damaged (CRC mismatch)" in p.stdout
    assert "nothing needed recovering" not in p.stdout
    p = run_minisim("inspect", tmp_path / "summary.mcap.recovered.mcap", cwd=tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr
    assert f"{sum(c[1] for c in chunks)} messages" in p.stdout


@pytest.mark.slow
def test_random_damage_anywhere_is_read_or_refused_in_process(trace, tmp_path):
    data, _, _ = trace
    rng = random.Random(13)
    bad = tmp_path / "fuzz.mcap"
    outcomes = set()
    for i in range(150):
        content = _flipped(data, rng.randrange(len(data)), 1 << rng.randrange(8))
        if i % 3 == 0:
            content = content[: rng.randrange(len(content))]
        bad.write_bytes(content)
        try:
            info = inspect_trace(bad)
            outcomes.add("warned" if info["warning"] else "read")
        except InspectError as exc:
            assert str(exc).startswith(str(bad))
            outcomes.add("refused")
        try:
            picture = from_trace(bad)
            assert picture.robots["robot"]["wellbeing"]["mean"]
        except PlotError as exc:
            assert str(exc).startswith(str(bad))
    assert outcomes == {"read", "warned", "refused"}


# ---------------------------------------------------------------- class 13: an ASCII file system
NAME = "casa-de-María-家"


def _ascii_env() -> dict[str, str]:
    """This environment with an ASCII file-system encoding: the C locale, neither coerced to
    UTF-8 (PEP 538) nor in UTF-8 mode (PEP 540)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("LC_", "LANG"))}
    env.update(LC_ALL="C", PYTHONCOERCECLOCALE="0", PYTHONUTF8="0")
    env.pop("PYTHONIOENCODING", None)
    return env


@pytest.mark.slow
def test_a_non_ascii_name_under_an_ascii_file_system_is_refused_before_the_run(tmp_path):
    env = _ascii_env()
    probe = subprocess.run(
        [sys.executable, "-c", "import sys; print(sys.getfilesystemencoding())"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert probe.stdout.strip() == "ascii", probe
    scenario = tmp_path / "casa.toml"
    scenario.write_text(f'name = "{NAME}"\n' + LOCKDOWN.read_text(), encoding="utf-8")
    for extra in ((), ("--no-trace",)):
        p = subprocess.run(
            [sys.executable, "-m", "minisim", "run", scenario.name, "--duration", "1h", *extra],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            encoding="utf-8",
            errors="replace",
            timeout=120,
        )
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert p.stderr.count("\n") == 1 and p.stdout == ""
        suffix = ".summary.json" if extra else ".mcap"
        # The key and the file name, quoted in ASCII (the terminal is an ASCII one).
        assert p.stderr.startswith("error: casa.toml: name: the default file name ")
        assert ascii(f"traces/{NAME}-seed0{suffix}") in p.stderr
        assert "in UTF-8 under this system's file-name encoding (ascii)" in p.stderr
        assert "run it under a UTF-8 locale" in p.stderr
        assert sorted(os.listdir(tmp_path)) == ["casa.toml"]  # no traces/ folder, empty or not
    # A scenario without a name is named after its file: "maría.toml", whose name the ASCII
    # locale cannot decode either.
    unnamed = tmp_path / "maría.toml"
    unnamed.write_bytes(LOCKDOWN.read_bytes())
    p = subprocess.run(
        [sys.executable, "-m", "minisim", "run", unnamed.name, "--duration", "1h"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        timeout=120,
    )
    assert p.returncode == 2 and b"Traceback" not in p.stderr, p.stderr
    # its name is the file's, read as UTF-8 (not the locale's undecodable bytes)
    assert b"name: the default file name 'traces/mar\\xeda-seed0.mcap'" in p.stderr
    assert not (tmp_path / "traces").exists()
    # An --out the locale can write: the run goes, its summary in UTF-8 (JSON's escapes for
    # the typed path's bytes), the scenario file attached by its UTF-8 name.
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "minisim",
            "run",
            unnamed.name,
            "--duration",
            "1h",
            "--out",
            "plain.mcap",
            "--quiet",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        timeout=120,
    )
    assert p.returncode == 0 and b"Traceback" not in p.stderr, p.stderr
    summary = json.loads((tmp_path / "plain.mcap.summary.json").read_text(encoding="utf-8"))
    assert summary["scenario"] == "maría"
    with (tmp_path / "plain.mcap").open("rb") as f:
        assert [a.name for a in make_reader(f).iter_attachments()] == ["maría.toml"]
    # Every other command's default output is refused the same way, before it runs.
    p = subprocess.run(
        [sys.executable, "-m", "minisim", "evaluate", scenario.name, "--seeds", "1"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        timeout=120,
    )
    assert p.returncode == 2 and b"Traceback" not in p.stderr, p.stderr
    assert b"the default output 'evaluations/casa-de-Mar\\xeda" in p.stderr
    assert not (tmp_path / "evaluations").exists()
    for name in ("plain.mcap", "plain.mcap.summary.json"):
        (tmp_path / name).unlink()
    unnamed.unlink()

    # Under a UTF-8 locale the same scenario runs: its files are named in UTF-8, and the trace
    # holds the name in UTF-8 too.
    env.update(LC_ALL="C.UTF-8")
    p = subprocess.run(
        [sys.executable, "-m", "minisim", "run", scenario.name, "--duration", "1h", "--quiet"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    names = sorted(os.listdir(os.fsencode(tmp_path / "traces")))
    assert names == [f"{NAME}-seed0.mcap{s}".encode() for s in ("", ".summary.json")]
    with (tmp_path / "traces" / f"{NAME}-seed0.mcap").open("rb") as f:
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    assert meta["minisim"]["scenario"] == NAME
    assert np.isfinite(from_trace(tmp_path / "traces" / f"{NAME}-seed0.mcap").end_s)


def test_a_name_is_written_only_as_its_utf8_bytes():
    # What the refusal above asks of every default file name, whatever the locale's encoding.
    for encoding in ("utf-8", "ascii", "iso8859-1", "cp1252"):
        assert named_in_utf8(Path("traces/lockdown-house-seed0.mcap"), encoding)
    assert named_in_utf8(Path(f"traces/{NAME}-seed0.mcap"), "utf-8")
    assert not named_in_utf8(Path(f"traces/{NAME}-seed0.mcap"), "ascii")  # cannot hold it
    # Latin-1 holds "María", as other bytes than UTF-8's: refused too.
    assert not named_in_utf8(Path("traces/casa-de-María-seed0.mcap"), "iso8859-1")
    # A name made of bytes an ASCII locale could not decode (a scenario without a name key in
    # "maría.toml" is named after the file: "mar\udcc3\udcada") is refused, not written.
    assert not named_in_utf8(Path("traces/mar\udcc3\udcada-seed0.mcap"), "ascii")
