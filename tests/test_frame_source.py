"""The one frame source of jbr's video code (jbr._video), used by jbr.measure.track_led
and jbr.mixing.analyse: files and frames in memory, their checks and their metadata."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from jbr._video import FrameSource, check_max_frames, open_frames, to_gray

cv2 = pytest.importorskip("cv2")

N, H, W, FPS = 6, 24, 32, 250.0


@pytest.fixture(scope="module")
def colour() -> np.ndarray:
    return np.random.default_rng(3).integers(0, 256, (N, H, W, 3), dtype=np.uint8)


def _write(path, frames, fourcc="FFV1", fps=FPS):
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps,
                         (frames.shape[2], frames.shape[1]))
    assert wr.isOpened(), f"codec {fourcc} unavailable"
    for f in frames:
        wr.write(f)
    wr.release()
    return path


def _cv2_read(path) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f)
    cap.release()
    return np.stack(out)


@pytest.fixture(scope="module", params=["FFV1", "MJPG"], ids=["lossless-ffv1", "lossy-mjpg"])
def video(request, colour, tmp_path_factory):
    return _write(tmp_path_factory.mktemp("frames") / "run.avi", colour, request.param)


# ------------------------------------------------------------------ same frames
def test_file_frames_are_what_opencv_reads(video, colour):
    ref = _cv2_read(video)
    with open_frames(video, colour=True) as src:
        assert isinstance(src, FrameSource)
        assert src.name == src.path == str(video)
        assert src.file_fps == FPS and src.n_hint == N
        got = np.stack(list(src))
    np.testing.assert_array_equal(got, ref)
    gray = np.stack(list(open_frames(video)))
    np.testing.assert_array_equal(
        gray, np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in ref]))


def test_lossless_file_and_array_give_identical_frames(colour, tmp_path):
    path = _write(tmp_path / "lossless.avi", colour, "FFV1")
    a = np.stack(list(open_frames(colour, colour=True)))
    f = np.stack(list(open_frames(path, colour=True)))
    np.testing.assert_array_equal(a, colour)
    np.testing.assert_array_equal(f, a)
    # gray: the file through OpenCV's conversion, the array through BT.601 fixed point
    # (within one gray level of each other)
    ga = np.stack(list(open_frames(colour)))
    gf = np.stack(list(open_frames(path)))
    assert ga.dtype == gf.dtype == np.uint8 and ga.shape == (N, H, W)
    assert np.abs(ga.astype(int) - gf).max() <= 1


def test_arrays_lists_and_generators_agree(colour):
    ref = np.stack(list(open_frames(colour, colour=True)))
    for given in (list(colour), (f for f in colour)):
        np.testing.assert_array_equal(np.stack(list(open_frames(given, colour=True))), ref)
    g = np.stack(list(open_frames(colour)))
    np.testing.assert_array_equal(np.stack(list(open_frames(g))), g)  # gray stays gray


def test_metadata_and_max_frames(video, colour):
    src = open_frames(colour, max_frames=4, label="<frames>")
    assert (src.name, src.path, src.file_fps, src.n_hint) == ("<frames>", None, None, 4)
    assert len(list(src)) == 4
    assert open_frames(colour).name == f"array{colour.shape}"
    assert open_frames(list(colour)).name == "list"
    assert open_frames(f for f in colour).n_hint is None
    with open_frames(video, max_frames=2) as src:
        assert src.n_hint == 2 and len(list(src)) == 2
    assert open_frames(video, max_frames=100).n_hint == N
    for bad in (0, -1, 2.0, True, "3"):
        with pytest.raises(ValueError, match=r"max_frames=.*: must be an integer >= 1"):
            check_max_frames(bad)
    assert check_max_frames(np.int64(3)) == 3 and check_max_frames(None) is None


def test_close_releases_a_file_read_in_part(video):
    src = open_frames(video)
    next(iter(src))
    src.close()
    src.close()  # twice is harmless
    assert list(src) == []  # the capture is released: nothing more is read


# ------------------------------------------------------------------ bad input
def test_missing_directory_empty_and_junk_files(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope.avi: no such video file \(the path "
                       r"does not exist\)"):
        open_frames(tmp_path / "nope.avi")
    with pytest.raises(FileNotFoundError, match=r"no such video file \(it is not a file\)"):
        open_frames(tmp_path)
    (tmp_path / "empty.avi").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty.avi: the video file is empty \(0 bytes\)"):
        open_frames(tmp_path / "empty.avi")
    (tmp_path / "junk.avi").write_bytes(b"not a video at all")
    with pytest.raises(ValueError, match=r"junk.avi: OpenCV could not open this video"):
        open_frames(tmp_path / "junk.avi", colour=True)


def test_a_video_without_frames_raises_when_read(tmp_path):
    path = tmp_path / "none.avi"
    cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), FPS, (W, H)).release()
    src = open_frames(path)  # the container opens; the frames are read lazily
    with pytest.raises(ValueError, match=r"none.avi: no frames could be read"):
        list(src)
    for empty in ([], np.zeros((0, H, W), np.uint8)):
        with pytest.raises(ValueError, match=r"no frames could be read \(the source "
                           r"contains no frames"):
            next(iter(open_frames(empty)))
    with pytest.raises(ValueError, match=r"<frames>: no frames could be read"):
        list(open_frames([], colour=True, label="<frames>"))


def test_bad_frames_and_arrays(colour):
    with pytest.raises(ValueError, match=r"video: an array of frames must have shape "
                       r"\(n, height, width, 3\), got \(24, 32, 3\)"):
        open_frames(colour[0], colour=True, arg="video")
    with pytest.raises(ValueError, match=r"frames array has shape \(24, 32\)"):
        open_frames(colour[0, ..., 0])
    with pytest.raises(ValueError, match=r"frames array has shape \(6, 24, 32, 2\)"):
        open_frames(colour[..., :2])
    with pytest.raises(ValueError, match=r"clip=3: must be a video path, an array "
                       r"\(n, h, w, 3\) or an iterable of frames"):
        open_frames(3, colour=True, arg="clip")
    # frames are checked as they are read, and named by their index
    bad = [colour[0], colour[1].astype(np.float64)]
    it = iter(open_frames(bad, colour=True))
    next(it)
    with pytest.raises(ValueError, match=r"frame 1: must be a colour image \(height, width, "
                       r"3\) of uint8, got shape \(24, 32, 3\) dtype float64"):
        next(it)
    with pytest.raises(ValueError, match=r"frame 0: must be a colour image .* shape \(24, 32\)"):
        list(open_frames([colour[0, ..., 0]], colour=True))
    with pytest.raises(ValueError,
                       match=r"frame 1 has integer values in \[300, 300\]; allowed: 0-255"):
        list(open_frames([colour[0, ..., 0], np.full((H, W), 300, np.int32)]))
    with pytest.raises(ValueError, match=r"frame 0 has dtype complex128"):
        list(open_frames([np.zeros((H, W), complex)]))


def test_gray_conversion_rules():
    assert to_gray(np.array([[True, False]])).tolist() == [[255, 0]]
    assert to_gray(np.array([[0.0, 0.5, 1.0]])).tolist() == [[0, 128, 255]]
    assert to_gray(np.full((2, 2, 1), 7, np.uint16)).tolist() == [[7, 7], [7, 7]]
    bgr = np.zeros((1, 3, 3), np.uint8)
    bgr[0, 0, 0], bgr[0, 1, 1], bgr[0, 2, 2] = 255, 255, 255  # blue, green, red
    assert to_gray(bgr).tolist() == [[29, 150, 76]]  # 0.114, 0.587, 0.299 of 255
    with pytest.raises(ValueError,
                       match=r"shot has floating-point values in \[2, 2\]; allowed: \[0, 1\]"):
        to_gray(np.full((2, 2), 2.0), name="shot")


def test_frames_in_memory_need_no_opencv(monkeypatch, colour, tmp_path):
    monkeypatch.setitem(sys.modules, "cv2", None)
    assert len(list(open_frames(colour, colour=True))) == N
    (tmp_path / "a.avi").write_bytes(b"x")
    with pytest.raises(ImportError, match=r"reading the video file .*a.avi.* needs OpenCV"):
        open_frames(tmp_path / "a.avi")
