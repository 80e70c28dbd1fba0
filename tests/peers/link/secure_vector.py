"""Test vectors of the sealed link (PROTOCOL.md, "Secure envelope") from libsodium.

The envelope is built here from the byte layout in PROTOCOL.md with libsodium's
XChaCha20-Poly1305 (IETF) through PyNaCl; nothing here imports the Rust code: the Rust
`Sealer` must produce the same bytes and the `Opener` must open them
(`tests/tests/link_golden.rs`).

Rerun: python -m venv .venv-peers && .venv-peers/bin/pip install -r tests/peers/link/requirements.txt
       .venv-peers/bin/python tests/peers/link/secure_vector.py
Writes tests/golden/link_secure.json. Deterministic: same bytes every run.
"""

import json
import struct
from pathlib import Path

from nacl.bindings import crypto_aead_xchacha20poly1305_ietf_encrypt

ROOT = Path(__file__).resolve().parents[3]


def envelope(key: bytes, key_id: int, boot_id: bytes, counter: int, packet: bytes) -> bytes:
    header = b"FE" + struct.pack("<BB", 1, key_id) + boot_id + struct.pack("<Q", counter)
    assert len(header) == 28
    nonce = boot_id + struct.pack("<Q", counter)
    sealed = crypto_aead_xchacha20poly1305_ietf_encrypt(packet, header, nonce, key)  # ciphertext || tag
    return header + sealed


def main():
    golden = json.loads((ROOT / "tests/golden/link_packets.json").read_text())
    # Inner packets: the peer-made plaintext packets of link_packets.json.
    packets = [bytes.fromhex(c["packet_hex"]) for c in golden["cases"]][:3]
    key = bytes(range(0x80, 0xA0))
    boot_id = struct.pack("<Q", 1_797_000_000_123_456_789) + bytes([0xB0, 0x07, 0x1D, 0x00, 0x11, 0x22, 0x33, 0x44])
    vectors = []
    for i, p in enumerate(packets):
        counter = [0, 1, 0x7FFFFFFF][i]
        vectors.append({"counter": counter, "packet": p.hex(), "envelope": envelope(key, 7, boot_id, counter, p).hex()})
    out = {"producer": "tests/peers/link/secure_vector.py (libsodium via PyNaCl 1.5.0)", "key": key.hex(), "key_id": 7,
           "boot_id": boot_id.hex(), "vectors": vectors}
    path = ROOT / "tests/golden/link_secure.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path.relative_to(ROOT)}: {len(vectors)} envelopes")


if __name__ == "__main__":
    main()
