"""`hil report`: one self-contained HTML file (no network), with the plots embedded."""
from __future__ import annotations

import base64
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from benchutil import FMCW_BENCH

from hil.cli import main
from hil.recording import FrameStatus, RecordingWriter, open_recording

PNG = b"\x89PNG\r\n\x1a\n"


class _Collect(HTMLParser):
    """Tags, attributes and text of a document (html.parser: what a browser would see)."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []
        self.open: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))
        if tag not in ("img", "meta", "br"):
            self.open.append(tag)

    def handle_endtag(self, tag):
        assert self.open and self.open[-1] == tag, f"</{tag}> closes <{self.open[-1] if self.open else None}>"
        self.open.pop()

    def handle_data(self, data):
        self.text.append(data)


def _parse(text: str) -> _Collect:
    doc = _Collect()
    doc.feed(text)
    doc.close()
    assert doc.open == [], f"unclosed tags {doc.open}"
    return doc


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    assert main(["acquire", str(FMCW_BENCH), "--frames", "3", "--out", str(out), "--set", "mock.realtime=false", "--set", "mock.process=inline",
                 "--set", "waveform.chirps=16"]) == 0
    return out / "recording.h5"


def test_report_is_self_contained_html_with_the_plots_embedded(recording, capsys):
    assert main(["report", str(recording)]) == 0
    path = recording.with_name("recording_report.html")
    assert capsys.readouterr().out.strip() == str(path)
    text = path.read_text(encoding="utf-8")
    doc = _parse(text)
    imgs = [attrs["src"] for tag, attrs in doc.tags if tag == "img"]
    assert len(imgs) == 4  # range profile, targets, I/Q, V-f calibration
    for src in imgs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == PNG
    # nothing to fetch: no http(s) URL anywhere, and every src/href is inline
    assert not re.search(r"https?://", text)
    for tag, attrs in doc.tags:
        for key in ("src", "href"):
            if key in attrs:
                assert attrs[key].startswith("data:"), (tag, attrs[key][:40])
    body = " ".join(doc.text)
    for expected in ("fmcw_bench.toml", "range resolution", "0.4997 m", "mock ADC board", "ADC-0001",
                     "frames committed", "None recorded", 'kind = "fmcw_sawtooth"', "Targets of frame 2"):
        assert expected in body, expected


def test_report_lists_fault_events_and_the_end_error(recording, tmp_path):
    # The session re-recorded with frame 1 lost on the link and an early end, as a faulty run writes it.
    path = tmp_path / "faulty.h5"
    with open_recording(recording) as rec:
        s = rec.schedule
        writer = RecordingWriter(path, config_toml=rec.config_toml, provenance=rec.provenance, hello=rec.hello,
                                 schedule_labels=s.labels, schedule_ticks=s.ticks, schedule_attrs=s.attrs,
                                 positions_m=rec.positions_m, n_samples=rec.n_samples, calibration=rec.calibration)
        for k in range(rec.n_frames):
            bad = k == 1
            writer.write_frame(t0_s=float(rec.t0_s[k]), iq=np.asarray(rec.iq[k]), valid=not bad,
                               status=int(FrameStatus.GAP | FrameStatus.OVERFLOW) if bad else 0,
                               dropped_samples=512 if bad else 0,
                               targets=rec.targets_of(k)[:0] if bad else rec.targets_of(k))
        writer.close_with_error("adc: stream stalled for 5 s")
    out = tmp_path / "ticket" / "report.html"
    assert main(["report", str(path), "--out", str(out), "--frame", "0"]) == 0
    body = " ".join(_parse(out.read_text(encoding="utf-8")).text)
    assert "ended early: adc: stream stalled for 5 s" in body
    assert "GAP, OVERFLOW" in body and "512" in body and "Targets of frame 0" in body
    assert re.search(r"invalid frames\s+1", body)
