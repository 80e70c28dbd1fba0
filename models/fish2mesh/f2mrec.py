"""Reader for `.f2mrec` recordings (format version 1, see docs/recording.md).

A small numpy-only reader for the training code. It follows the Rust reader's rules:
O(1) open from the index footer when valid, otherwise a scan of record headers (seeking
past payloads); a torn last record is reported in `Recording.truncated_tail` and every
frame before it reads; a frame whose CRC fails raises `CorruptFrame` for that frame only.

    rec = f2mrec.Recording("walk.f2mrec")
    for i in range(len(rec)):
        meta, payload, gt = rec.read(i)   # gt is None or a dict of numpy arrays
        rgb = rec.rgb(i)                  # HxWx3 uint8 (raw formats; MJPEG needs cv2)
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Optional

import numpy as np

FILE_MAGIC = b"\x89F2MREC\n"
FORMAT_VERSION = 1
FRAME_MAGIC = b"F2MF"
INDEX_MAGIC = b"F2MI"
TRAILER_MAGIC = b"F2MT"
HEADER_FIXED = 24
RECORD_HEADER = 52
MIN_RECORD = 56
GT_V1_LEN = 884
MAX_PAYLOAD = 256 << 20
MAX_GT = 64 << 10
FOURCC = {b"YUYV": "YUYV", b"GREY": "GREY", b"RGB3": "RGB24", b"MJPG": "MJPEG"}
OCCLUSION_TESTED = 1
MOUNT_KNOWN = 2

_REC = struct.Struct("<4sIIIQ4sIIIIII")  # 52 bytes, record header incl. header_crc
assert _REC.size == RECORD_HEADER


class FormatError(Exception):
    """The file header is unusable."""


class CorruptFrame(Exception):
    def __init__(self, path, index, offset, field, stored, computed):
        super().__init__(
            f"{path}: frame {index} at byte {offset}: `{field}` mismatch: "
            f"stored {stored:#010x}, computed {computed:#010x}")
        self.index, self.offset, self.field = index, offset, field


@dataclass(frozen=True)
class FrameMeta:
    index: int
    offset: int
    record_len: int
    v4l2_sequence: int
    ts_capture_ns: int
    pixel_format: str
    width_px: int
    height_px: int
    stride_bytes: int
    payload_len: int
    gt_len: int


def _parse_header52(b: bytes):
    """(fields, ok): ok when magic, header CRC and lengths check."""
    if len(b) < RECORD_HEADER:
        return None, False
    f = _REC.unpack_from(b)
    if f[0] != FRAME_MAGIC or zlib.crc32(b[:48]) != f[11]:
        return f, False
    record_len, payload_len, gt_len = f[1], f[9], f[10]
    if payload_len > MAX_PAYLOAD or gt_len > MAX_GT or record_len != MIN_RECORD + payload_len + gt_len:
        return f, False
    return f, True


def parse_ground_truth(b: bytes) -> dict:
    version, flags, subject_id = struct.unpack_from("<HHI", b, 0)
    if version == 0 or len(b) < GT_V1_LEN:
        raise ValueError(f"ground truth: expected gt_version >= 1 and >= {GT_V1_LEN} bytes, "
                         f"found version {version}, {len(b)} bytes")
    f = np.frombuffer(b, dtype="<f4", count=(876 - 8) // 4, offset=8)
    in_image, visible = struct.unpack_from("<II", b, 876)
    return {
        "gt_version": version,
        "flags": flags,
        "subject_id": subject_id,
        "betas": f[0:10].copy(),
        "pose_axis_angle": f[10:82].reshape(24, 3).copy(),
        "transl_m": f[82:85].copy(),
        "joints_in_cam_m": f[85:157].reshape(24, 3).copy(),
        "joints_2d_px": f[157:205].reshape(24, 2).copy(),
        "cam_from_head": f[205:217].reshape(3, 4).copy(),
        "in_image": in_image,
        "visible": visible,
    }


def yuyv_to_rgb(yuyv: np.ndarray) -> np.ndarray:
    """HxWx2 YUYV -> HxWx3 RGB, BT.601 limited range, OpenCV's 20-bit fixed point."""
    h, w = yuyv.shape[:2]
    q = yuyv.reshape(h, w // 2, 4).astype(np.int64)
    y = np.maximum(q[..., [0, 2]] - 16, 0) * 1220542            # (h, w/2, 2)
    u, v = q[..., 1:2] - 128, q[..., 3:4] - 128
    half = 1 << 19
    r = (y + half + 1673527 * v) >> 20
    g = (y + half - 852492 * v - 409993 * u) >> 20
    b = (y + half + 2116026 * u) >> 20
    rgb = np.stack([r, g, b], axis=-1).reshape(h, w, 3)
    return np.clip(rgb, 0, 255).astype(np.uint8)


class Recording:
    def __init__(self, path):
        self.path = str(path)
        self._f = open(self.path, "rb")
        self._f.seek(0, 2)
        self.file_len = self._f.tell()
        self._read_header()
        self.offsets: list[int] = []
        self.truncated_tail: Optional[int] = None
        self.damaged: list[tuple[int, int]] = []  # (offset, frames lost)
        self.indexed = self._try_index()
        if not self.indexed:
            self._scan()

    def close(self):
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __len__(self):
        return len(self.offsets)

    def _read_at(self, offset: int, n: int) -> bytes:
        self._f.seek(offset)
        return self._f.read(n)

    def _read_header(self):
        fixed = self._read_at(0, HEADER_FIXED)
        if fixed[:8] != FILE_MAGIC:
            raise FormatError(f"{self.path}: header field `magic`: expected {FILE_MAGIC!r}, found {fixed[:8]!r}")
        if len(fixed) < HEADER_FIXED:
            raise FormatError(f"{self.path}: file header: expected at least 28 bytes, found {self.file_len}")
        version, _flags, header_len, clen, mlen = struct.unpack_from("<HHIII", fixed, 8)
        if version != FORMAT_VERSION:
            raise FormatError(f"{self.path}: header field `version`: expected {FORMAT_VERSION}, found {version}")
        if header_len != 28 + clen + mlen or header_len > self.file_len:
            raise FormatError(f"{self.path}: header field `header_len`: expected {28 + clen + mlen} "
                              f"within the file, found {header_len}")
        allb = self._read_at(0, header_len)
        stored = struct.unpack_from("<I", allb, header_len - 4)[0]
        if zlib.crc32(allb[:-4]) != stored:
            raise FormatError(f"{self.path}: header_crc mismatch")
        self.version = version
        self.header_len = header_len
        self.calibration_toml = allb[24:24 + clen].decode("utf-8")
        meta, b = [], allb[24 + clen:header_len - 4]
        while b:
            (kl,) = struct.unpack_from("<H", b, 0)
            key = b[2:2 + kl].decode("utf-8")
            (vl,) = struct.unpack_from("<I", b, 2 + kl)
            meta.append((key, b[6 + kl:6 + kl + vl].decode("utf-8")))
            b = b[6 + kl + vl:]
        self.metadata_items = meta
        self.metadata = {}
        for k, v in meta:
            self.metadata.setdefault(k, v)

    def _try_index(self) -> bool:
        end = self.file_len
        if end < self.header_len + 20 + 16:
            return False
        t = self._read_at(end - 16, 16)
        index_at, magic, crc = struct.unpack("<Q4sI", t)
        if magic != TRAILER_MAGIC or zlib.crc32(t[:12]) != crc:
            return False
        if not (self.header_len <= index_at < end - 16):
            return False
        fixed = self._read_at(index_at, 16)
        if len(fixed) < 16:
            return False
        n = struct.unpack_from("<I", fixed, 8)[0]
        if 20 + 8 * n != end - 16 - index_at or n * MIN_RECORD > index_at - self.header_len:
            return False
        rec = self._read_at(index_at, end - 16 - index_at)
        if rec[:4] != INDEX_MAGIC or len(rec) < 20:
            return False
        record_len, n = struct.unpack_from("<II", rec, 4)
        if record_len != 20 + 8 * n or record_len != len(rec):
            return False
        if zlib.crc32(rec[:-4]) != struct.unpack_from("<I", rec, len(rec) - 4)[0]:
            return False
        offs = np.frombuffer(rec, dtype="<u8", count=n, offset=16).tolist()
        prev = self.header_len
        for o in offs:
            if o < prev or o + MIN_RECORD > index_at:
                return False
            prev = o
        self.offsets = offs
        self.data_end = index_at
        return True

    def _index_at(self, pos: int, length: int):
        room = (pos - self.header_len) // MIN_RECORD
        if length < 20 or pos + length > self.file_len or length > 20 + 8 * room:
            return None
        rec = self._read_at(pos, length)
        n = struct.unpack_from("<I", rec, 8)[0]
        if len(rec) != length or length != 20 + 8 * n or rec[:4] != INDEX_MAGIC:
            return None
        if zlib.crc32(rec[:-4]) != struct.unpack_from("<I", rec, length - 4)[0]:
            return None
        return n

    def _resync(self, start: int):
        chunk = 64 << 10
        base = start
        while base + 4 <= self.file_len:
            data = self._read_at(base, chunk)
            hits = []
            for magic in (FRAME_MAGIC, INDEX_MAGIC):
                k = data.find(magic)
                while k >= 0:
                    hits.append(k)
                    k = data.find(magic, k + 1)
            for k in sorted(hits):
                q = base + k
                hb = self._read_at(q, RECORD_HEADER)
                if hb[:4] == FRAME_MAGIC:
                    f, ok = _parse_header52(hb)
                    if ok:
                        return q, f[2]
                elif len(hb) >= 8:
                    n = self._index_at(q, struct.unpack_from("<I", hb, 4)[0])
                    if n is not None:
                        return q, n
            if len(data) < chunk:
                break
            base += len(data) - 3
        return None

    def _scan(self):
        end, pos = self.file_len, self.header_len
        self.data_end = end
        while pos < end:
            hb = self._read_at(pos, RECORD_HEADER)
            if len(hb) < 4:
                return self._tail(pos)
            if hb[:4] == FRAME_MAGIC:
                if len(hb) < RECORD_HEADER:
                    return self._tail(pos)
                f, ok = _parse_header52(hb)
                if ok:
                    if pos + f[1] > end:
                        return self._tail(pos)
                    if f[2] != len(self.offsets):
                        raise FormatError(f"{self.path}: record at byte {pos}, field `frame_index`: "
                                          f"expected {len(self.offsets)}, found {f[2]}")
                    self.offsets.append(pos)
                    pos += f[1]
                    continue
            elif hb[:4] == INDEX_MAGIC:
                if len(hb) < 8:
                    return self._tail(pos)
                length = struct.unpack_from("<I", hb, 4)[0]
                if pos + length > end:
                    return self._tail(pos)
                if self._index_at(pos, length) is not None:
                    after = pos + length
                    if after + 16 > end:
                        return self._tail(pos)
                    t = self._read_at(after, 16)
                    index_at, magic, crc = struct.unpack("<Q4sI", t)
                    if magic == TRAILER_MAGIC and zlib.crc32(t[:12]) == crc and index_at == pos:
                        if after + 16 == end:
                            self.data_end = pos
                            return None
                        pos = after + 16
                    else:
                        pos = after
                    continue
            found = self._resync(pos + 1)
            if found is None:
                if len(hb) == RECORD_HEADER and hb[:4] == FRAME_MAGIC \
                        and _REC.unpack_from(hb)[1] == end - pos and end - pos >= MIN_RECORD:
                    self._lose(pos, end, len(self.offsets) + 1)
                    return None
                return self._tail(pos)
            q, next_index = found
            self._lose(pos, q, next_index)
            pos = q
        return None

    def _lose(self, start, stop, next_index):
        lost = next_index - len(self.offsets)
        if lost < 0 or lost > (stop - start) // MIN_RECORD:
            raise FormatError(f"{self.path}: record at byte {stop}, field `frame_index`: "
                              f"expected {len(self.offsets)}.., found {next_index}")
        self.offsets.extend([start] * lost)
        self.damaged.append((start, lost))

    def _tail(self, pos):
        self.truncated_tail = pos
        self.data_end = pos

    def meta(self, i: int) -> FrameMeta:
        off = self.offsets[i]
        hb = self._read_at(off, RECORD_HEADER)
        f, ok = _parse_header52(hb)
        if not ok:
            stored = struct.unpack_from("<I", hb, 48)[0] if len(hb) >= RECORD_HEADER else 0
            raise CorruptFrame(self.path, i, off, "header_crc", stored, zlib.crc32(hb[:48]))
        if f[2] != i:
            raise ValueError(f"{self.path}: frame {i} at byte {off}: field `frame_index`: expected {i}, found {f[2]}")
        if off + f[1] > self.data_end:
            raise ValueError(f"{self.path}: frame {i} at byte {off}: field `record_len`: beyond the frames")
        if f[5] not in FOURCC:
            raise ValueError(f"{self.path}: frame {i}: field `pixel_format`: expected YUYV, GREY, RGB3 or MJPG, found {f[5]!r}")
        return FrameMeta(i, off, f[1], f[3], f[4], FOURCC[f[5]], f[6], f[7], f[8], f[9], f[10])

    def read(self, i: int):
        """(FrameMeta, payload uint8 array, ground truth dict or None)."""
        m = self.meta(i)
        rec = self._read_at(m.offset, m.record_len)
        stored = struct.unpack_from("<I", rec, m.record_len - 4)[0]
        computed = zlib.crc32(rec[:-4])
        if stored != computed:
            raise CorruptFrame(self.path, i, m.offset, "record_crc", stored, computed)
        payload = np.frombuffer(rec, dtype=np.uint8, count=m.payload_len, offset=RECORD_HEADER)
        gt = None
        if m.gt_len:
            at = RECORD_HEADER + m.payload_len
            gt = parse_ground_truth(rec[at:at + m.gt_len])
        return m, payload, gt

    def rgb(self, i: int) -> np.ndarray:
        """Frame `i` as HxWx3 uint8 RGB."""
        m, p, _ = self.read(i)
        w, h, s = m.width_px, m.height_px, m.stride_bytes
        if m.pixel_format == "MJPEG":
            import cv2  # optional dependency, only for MJPEG
            bgr = cv2.imdecode(p, cv2.IMREAD_COLOR)
            return bgr[..., ::-1].copy()
        bpp = {"YUYV": 2, "GREY": 1, "RGB24": 3}[m.pixel_format]
        buf = np.zeros(s * h, dtype=np.uint8)
        buf[:len(p)] = p[:s * h]
        rows = buf.reshape(h, s)[:, :w * bpp]
        if m.pixel_format == "YUYV":
            return yuyv_to_rgb(rows.reshape(h, w, 2))
        if m.pixel_format == "GREY":
            return np.repeat(rows.reshape(h, w, 1), 3, axis=2)
        return rows.reshape(h, w, 3).copy()
