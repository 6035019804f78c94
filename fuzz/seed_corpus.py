#!/usr/bin/env python3
"""Writes the seed inputs of every fuzz target into fuzz/corpus/<target>/ (seed-*.bin).

Seeds come from the project's real data: the golden capture of protocol v1
(drivers/tests/captures/session_v1.hex), the request frames the station sends, slcan lines
and SDO/TPDO frames as docs/protocol.md §9 lays them out, the positioner dialogue of
docs/rig.md §3, examples/*.toml, and the CSV files under fuzz/seeds/ (exported by
`strapcal export`). Each target's header byte(s) are explained in its harness
(drivers/tests/fuzz_harness/, tests/station/fuzz_harness/). Run from the repository root:
    python3 fuzz/seed_corpus.py
"""
import pathlib
import struct

ROOT = pathlib.Path(__file__).resolve().parent.parent
CORPUS = ROOT / "fuzz" / "corpus"


def crc16(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def cobs(data: bytes) -> bytes:
    out, block = bytearray(), bytearray()
    for b in data:
        if b == 0:
            out += bytes([len(block) + 1]) + block
            block = bytearray()
        else:
            block.append(b)
            if len(block) == 254:
                out += bytes([255]) + block
                block = bytearray()
    out += bytes([len(block) + 1]) + block
    return bytes(out)


def frame(payload: bytes) -> bytes:
    return cobs(payload + struct.pack("<H", crc16(payload))) + b"\x00"


def write(target: str, seeds: list[bytes]) -> None:
    d = CORPUS / target
    d.mkdir(parents=True, exist_ok=True)
    for i, seed in enumerate(seeds):
        (d / f"seed-{i:02}.bin").write_bytes(seed)


def capture() -> list[bytes]:
    text = (ROOT / "drivers/tests/captures/session_v1.hex").read_text()
    lines = [line.split("#")[0].split() for line in text.splitlines()]
    return [bytes(int(b, 16) for b in line) for line in lines if line]


def main() -> None:
    frames = capture()
    whole = b"".join(frames)
    write("frame_decoder", [b"\x00" + whole, b"\x05" + whole] + [b"\x00" + f for f in frames])
    write("host_decoder", [b"\x80" + whole, b"\x03" + whole] + [b"\x80" + f for f in frames])

    coefficients = bytes([6]) + b"".join(struct.pack("<dd", 1e-4 * i, 1.0 + 1e-5 * i) for i in range(6))
    requests = [
        bytes([0x01]),
        bytes([0x02]) + struct.pack("<II", 1000, 0x3F),
        bytes([0x03]) + struct.pack("<I", 0x3F) + bytes([1]),
        bytes([0x04]),
        bytes([0x05]),
        bytes([0x06]) + coefficients,
        bytes([0x07]),
    ]
    session = b"".join(frame(r) for r in requests)
    write("device_decoder", [session] + [frame(r) for r in requests])

    slcan = [b"S6\rO\r", b"t1230\rt12321122\r", b"T1234567F811223344556677881234\r", b"r7FF8\rR000000010\r",
             b"\r\x07z\rZ\rC\r", b"t18180401020304050607\r\n"]
    write("slcan_codec", [b"\x00" + s for s in slcan] + [b"\x03" + b"".join(slcan)])

    # SDO client: [kind, index lo, index hi, sub, n, frame_len, responses...]
    up_expedited = bytes([0x4B, 0x17, 0x10, 0, 100, 0, 0, 0])
    up_segmented = bytes([0x41, 0x08, 0x10, 0, 24, 0, 0, 0]) + bytes([0x00]) + b"strapca" + bytes([0x10]) + b"l simul" \
        + bytes([0x00]) + b"ated bl" + bytes([0x17]) + b"ock" + bytes(4)
    down = bytes([0x60, 0x00, 0x20, 0, 0, 0, 0, 0]) + bytes([0x20] + [0] * 7) + bytes([0x30] + [0] * 7)
    write("sdo_client", [
        bytes([0, 0x17, 0x10, 0, 0, 7]) + up_expedited,
        bytes([0, 0x08, 0x10, 0, 0, 7]) + up_segmented,
        bytes([1, 0x00, 0x20, 0, 2, 7]) + down,
        bytes([0, 0x00, 0x10, 0, 0, 7]) + bytes([0x80, 0x00, 0x10, 0, 0, 0, 2, 6]),
    ])
    # SDO server: [frame_len, requests...]
    write("sdo_server", [
        bytes([7]) + bytes([0x40, 0x18, 0x10, 4, 0, 0, 0, 0]),
        bytes([7]) + bytes([0x40, 0x08, 0x10, 0, 0, 0, 0, 0]) + bytes([0x60] + [0] * 7) + bytes([0x70] + [0] * 7),
        bytes([7]) + bytes([0x2B, 0x17, 0x10, 0, 0xE8, 0x03, 0, 0]),
        bytes([7]) + bytes([0x21, 0x00, 0x21, 1, 16, 0, 0, 0]) + bytes([0x00] + [0] * 7) + bytes([0x10] + [0] * 7)
        + bytes([0x0B, 0, 0xF0, 0x3F, 0, 0, 0, 0]),
        bytes([7]) + bytes([0x80, 0x00, 0x10, 0, 0, 0, 4, 5]),
    ])
    # TPDO: [channels, (k, len, data...)...]
    def i24(v: int) -> bytes:
        return (v & 0xFFFFFF).to_bytes(3, "little")
    tpdo = b""
    for counter in range(3):
        for k in range(3):
            data = bytes([counter]) + i24(1000 * k + counter) + i24(-1000 * k - 1)
            tpdo += bytes([k, len(data)]) + data
    write("tpdo_decode", [bytes([6]) + tpdo, bytes([5]) + tpdo, bytes([1, 0, 4, 0]) + i24(-8388608)])

    replies = [b"ID acme rate table 2.1\r\n", b"STATUS SETTLED\r\n", b"OK\r\n", b"OK\r\n", b"OK\r\n", b"SETTLED\r\n"]
    write("positioner_host", [
        bytes([0b11100100]) + b"ID acme rate table 2.1\r\nSTATUS MOVING\r\nOK\r\nOK\r\nOK\r\nSETTLED\r\n",
        bytes([0b00000000]) + b"".join(replies),
        bytes([0b00011011]) + b"ERR 3 not settled\r\nID x\r\nOK\r\nSTATUS ERROR 5\r\nERR 5 motor fault\r\n",
        bytes([0b01010101]) + b"\r\nSTATUS\r\n" + b"X" * 300 + b"\r\nID again\r\nOK\r\n",
    ])
    write("positioner_device", [
        b"ID?\r\nPOS 180 0 0\r\nSTATUS?\r\nWAIT 120000\r\nRATE Z 10.5\r\nSTOP\r\n",
        b"POS 0 90 0\nRATE x -1e-3\nRATE Q 1\nWAIT abc\nPOS 1 2\nFOO\n",
        b"STATUS?\r\n" + b"P" * 300 + b"\r\nID?\r\n",
    ])

    write("block_toml", [(ROOT / "examples/block.toml").read_bytes()])
    write("station_toml", [(ROOT / "examples/station.toml").read_bytes()])

    doc = (ROOT / "docs/sensor-csv.md").read_text()
    example = doc[doc.index("# strapcal sensor segments (docs/sensor-csv.md)\n# serial"):]
    example = example[: example.index("```")].encode()
    header = example.splitlines()[5] + b"\n"
    write("sensor_csv", [example, header + b"7,verify,0.6,0,0.8,0.8,0,-0.6,0,0,0,1e-3,2e-3,-9.81,1e-5,2e-5,3e-5\n" * 3])
    # `strapcal export RUN --samples` of a noise run: one column per channel, volts.
    rows = [f"{1e-6 * ((37 * i) % 11 - 5):.9f},{2.5 + 1e-6 * ((53 * i) % 7 - 3):.9f}" for i in range(64)]
    write("allan_csv", [b"\x00ax,ay\n" + "\n".join(rows).encode() + b"\n", b"\x02ax\n1.0\n2.0\n1.5\n\n3\n"])

    # NVM images (docs/nvm.md), committed under fuzz/seeds/nvm/: full.bin is what `strapcal
    # nvm SERIAL -o` wrote after a simulated `full` run; the others were written by the
    # independent encoder of tests/interop/nvm_check.py's author from docs/nvm.md (three
    # thermal groups, pendulosity and a skippable 0x123 section; the same sections shuffled;
    # a singular S).
    nvm = sorted((ROOT / "fuzz/seeds/nvm").glob("*.bin"))
    write("nvm_image", [p.read_bytes() for p in nvm])

    # HTTP: one request line per input: "METHOD PATH?QUERY".
    write("http_extract", [
        b"GET /api/devices", b"GET /api/devices/SB-EXAMPLE-01/coefficients", b"GET /api/devices/SB-EXAMPLE-01/runs",
        b"GET /api/runs/1", b"GET /api/runs/1/noise", b"GET /runs/1/allan/ax.svg", b"GET /devices/SB-EXAMPLE-01",
        b"GET /", b"GET /api/runs/18446744073709551616", b"GET /api/devices/%E2%82%AC/runs?limit=5",
    ])


if __name__ == "__main__":
    main()
