"""The CSV readers of ``raytrack track``: every malformed file is an InputError naming file and row."""

from __future__ import annotations

import csv
import os
import sys

import pytest

from raytrack.errors import InputError
from raytrack.tracking.csvio import MAX_LINE_CHARS, read_anchors, read_measurements

ANCHORS = "anchor_id,x_m,y_m,z_m\nA1,0,0,2.5\nA2,5,0,2.5\nA3,0,5,2.5\n"
MEAS = "time_s,anchor_id,toa_s,rss_dbm\n0.0,A1,1e-8,-60\n0.0,A2,2e-8,-62\n0.1,A1,1.1e-8,-60\n0.1,A3,3e-8,-70\n"


def _write(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path


def test_the_reference_files_read(tmp_path):
    anchors = read_anchors(_write(tmp_path, "a.csv", ANCHORS), default_z_m=1.0)
    meas = read_measurements(_write(tmp_path, "m.csv", MEAS), anchors.ids)
    assert anchors.ids == ("A1", "A2", "A3") and meas.toa_s.shape == (2, 3)
    assert meas.rows.tolist() == [2, 4]


@pytest.mark.parametrize("quoted", [False, True])
def test_a_field_over_the_csv_limit_names_the_row(tmp_path, quoted):
    big = "x" * (csv.field_size_limit() + 1)
    field = f'"{big}"' if quoted else big
    path = _write(tmp_path, "m.csv", MEAS + f"0.2,{field},1e-8,-60\n")
    with pytest.raises(InputError, match=rf"m.csv: row 6: not a valid CSV row \(field larger than field limit"):
        read_measurements(path, ("A1", "A2", "A3"))
    path = _write(tmp_path, "a.csv", f"anchor_id,x_m,y_m\nA1,{field},0\n")
    with pytest.raises(InputError, match=r"a.csv: row 2: not a valid CSV row"):
        read_anchors(path, default_z_m=1.0)


def test_a_field_over_the_limit_in_the_header(tmp_path):
    path = _write(tmp_path, "a.csv", "anchor_id,x_m," + "y" * (csv.field_size_limit() + 1) + "\nA1,0,0\n")
    with pytest.raises(InputError, match=r"a.csv: row 1: not a valid CSV row"):
        read_anchors(path, default_z_m=1.0)


def test_a_line_over_the_line_limit_is_refused_before_it_is_held(tmp_path):
    path = _write(tmp_path, "m.csv", MEAS + "0.2,A1," + "1" * (MAX_LINE_CHARS + 10) + "\n")
    with pytest.raises(InputError, match=rf"m.csv: row 6: the line is longer than {MAX_LINE_CHARS} characters"):
        read_measurements(path, ("A1", "A2", "A3"))


@pytest.mark.parametrize("row", [1, 2, 4, 5])
def test_text_that_is_not_utf8_names_its_row(tmp_path, row):
    lines = MEAS.encode().splitlines(keepends=True)
    lines[row - 1] = lines[row - 1].replace(b"A", b"\xe9", 1).replace(b"time", b"t\xffme", 1)
    path = _write(tmp_path, "m.csv", b"".join(lines))
    with pytest.raises(InputError, match=rf"m.csv: row {row}: not UTF-8 text \(byte 0x(e9|ff) at column \d+\); "
                                         r"save the file as UTF-8"):
        read_measurements(path, ("A1", "A2", "A3"))


def test_latin1_past_the_first_decoded_chunk_names_its_row(tmp_path):
    rows = [f"{k * 0.1:.1f},A1,1e-8,-60\n" for k in range(3000)]  # ~60 kB: the bad byte is chunks away
    rows[2500] = "250.0,A\xe91,1e-8,-60\n"
    path = _write(tmp_path, "m.csv", ("time_s,anchor_id,toa_s,rss_dbm\n" + "".join(rows)).encode("latin-1"))
    with pytest.raises(InputError, match=r"m.csv: row 2502: not UTF-8 text \(byte 0xe9 at column 8\)"):
        read_measurements(path, ("A1",))


def test_a_utf8_bom_and_crlf_still_read(tmp_path):
    path = _write(tmp_path, "a.csv", b"\xef\xbb\xbf" + ANCHORS.replace("\n", "\r\n").encode())
    assert read_anchors(path, default_z_m=1.0).ids == ("A1", "A2", "A3")


def test_a_nul_byte_is_a_clear_error_or_read(tmp_path):
    path = _write(tmp_path, "a.csv", "anchor_id,x_m,y_m\nA\x001,0,0\n")
    try:
        table = read_anchors(path, default_z_m=1.0)
    except InputError as exc:  # Python < 3.11: "line contains NUL"
        assert "a.csv: row 2" in str(exc)
    else:
        assert table.ids == ("A\x001",)


def test_a_directory_or_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"cannot read anchors file .*: Is a directory|Permission denied"):
        read_anchors(tmp_path, default_z_m=1.0)
    with pytest.raises(InputError, match=r"cannot read measurements file .*nothing.csv"):
        read_measurements(tmp_path / "nothing.csv", ("A1",))


@pytest.mark.skipif(sys.platform == "win32" or not hasattr(os, "pipe"), reason="needs a pipe")
def test_a_pipe_is_read_and_its_bad_bytes_named():
    r, w = os.pipe()
    os.write(w, MEAS.encode() + b"0.2,\xff,1,1\n")
    os.close(w)
    with pytest.raises(InputError, match=rf"/dev/fd/{r}: row 6: not UTF-8 text \(byte 0xff at column 5\)"):
        read_measurements(f"/dev/fd/{r}", ("A1", "A2", "A3"))
    os.close(r)


def test_long_values_are_cut_in_messages(tmp_path):
    path = _write(tmp_path, "m.csv", MEAS + "0.2," + "Z" * 5000 + ",1e-8,-60\n")
    with pytest.raises(InputError, match=r"m.csv: row 6: unknown anchor id 'ZZZ+\.\.\.'") as info:
        read_measurements(path, ("A1", "A2", "A3"))
    assert len(str(info.value)) < 200
