#!/usr/bin/env python3
"""Play the strapcal block with python-canopen's LocalNode, behind an slcan adapter on a pty.

The forward direction of the interop tests: python-canopen's own SDO server and NMT slave,
built from the shipped EDS (``docs/strapcal-block.eds``), answer strapcal's CANopen host.
The node sits on a python-can virtual bus; a small slcan (Lawicel) adapter emulator bridges
that bus to a pseudo-terminal, adapter side of the protocol: ``Sn``/``O``/``C`` answered CR,
``t``/``T`` lines sent to the bus and answered ``z``/``Z``, bus frames written as ``t``/``T``
lines while open, BEL for anything else.

Only what the EDS cannot say is added: the serial text (0x2000), the software version
(0x100A), the identity serial (0x1018:4, FNV-1a of the text) and the coefficient table's
staging and commit (0x2200 reads return what 0x2201 "save" committed, as the block does).

Prints the pty path on stdout, then serves until stdin closes or it is killed.
"""

import argparse
import os
import struct
import sys
import threading
import tty

try:
    import can
    import canopen
    from canopen.sdo import SdoAbortedError
except ImportError as e:  # pragma: no cover - environment problem
    print(f"local_block.py: {e}; install tests/interop/requirements.txt", file=sys.stderr)
    sys.exit(2)

SAVE = 0x65766173
DEVICE_STATE = 0x08000022


def fnv1a32(text):
    """0x1018:4 of the strapcal block: FNV-1a (32-bit) of the serial text."""
    h = 0x811C9DC5
    for b in text.encode():
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return h


class SlcanAdapter:
    """Adapter side of slcan on a pty master, bridged to a python-can bus."""

    def __init__(self, master_fd, bus):
        self.fd = master_fd
        self.bus = bus
        self.open = False
        self.lock = threading.Lock()
        self.errors = []

    def write(self, data):
        with self.lock:
            os.write(self.fd, data)

    def handle(self, line):
        if line[:1] == b"S" and len(line) == 2 and not self.open:
            return b"\r"
        if line == b"O":
            self.open = True
            return b"\r"
        if line == b"C":
            self.open = False
            return b"\r"
        if line[:1] in (b"t", b"T") and self.open:
            extended = line[:1] == b"T"
            width = 8 if extended else 3
            try:
                can_id = int(line[1:1 + width], 16)
                dlc = int(line[1 + width:2 + width], 10)
                data = bytes.fromhex(line[2 + width:].decode())
            except ValueError:
                return b"\a"
            if len(data) != dlc or dlc > 8:
                return b"\a"
            self.bus.send(can.Message(arbitration_id=can_id, is_extended_id=extended, data=data))
            return b"Z\r" if extended else b"z\r"
        return b"\a"

    def from_host(self):
        buf = b""
        while True:
            try:
                chunk = os.read(self.fd, 4096)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"\r" in buf:
                line, buf = buf.split(b"\r", 1)
                self.write(self.handle(line.strip(b"\n")))

    def to_host(self):
        while True:
            msg = self.bus.recv(0.5)
            if msg is None or not self.open or msg.is_error_frame:
                continue
            if msg.is_extended_id:
                head = f"T{msg.arbitration_id:08X}{msg.dlc}"
            else:
                head = f"t{msg.arbitration_id:03X}{msg.dlc}"
            self.write((head + bytes(msg.data).hex().upper() + "\r").encode())


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--eds", required=True, help="the block's EDS file")
    parser.add_argument("--node-id", type=int, default=5, help="CANopen node id to play")
    parser.add_argument("--serial", default="SB-LOCAL-1", help="serial number text (0x2000)")
    parser.add_argument("--firmware", default="python-canopen", help="software version (0x100A)")
    args = parser.parse_args()

    channel = "strapcal-interop-%d" % os.getpid()
    node_bus = can.Bus(interface="virtual", channel=channel)
    adapter_bus = can.Bus(interface="virtual", channel=channel)
    network = canopen.Network(node_bus)
    network.connect()
    node = canopen.LocalNode(args.node_id, args.eds)
    network.add_node(node)

    node.set_data(0x2000, 0, args.serial.encode())
    node.set_data(0x100A, 0, args.firmware.encode())
    node.set_data(0x1018, 4, struct.pack("<I", fnv1a32(args.serial)))
    channels = node.sdo[0x2001][2].raw
    staged = {}
    nvm = {}

    def on_write(index, subindex, data, **_):
        if index == 0x2200 and subindex >= 1:
            if len(data) != 16:
                raise SdoAbortedError(0x06070010)
            staged[subindex] = bytes(data)
        elif index == 0x2201:
            value, = struct.unpack("<I", data)
            if value != SAVE:
                raise SdoAbortedError(0x06090030)
            complete = len(staged) == channels
            entries = dict(staged)
            staged.clear()
            if not complete:
                raise SdoAbortedError(DEVICE_STATE)
            nvm.clear()
            nvm.update(entries)

    def on_read(index, subindex, **_):
        if index != 0x2200:
            return None
        if subindex == 0:
            return len(nvm)
        if subindex not in nvm:
            raise SdoAbortedError(DEVICE_STATE)
        return nvm[subindex]

    node.add_write_callback(on_write)
    node.add_read_callback(on_read)

    master, slave = os.openpty()
    tty.setraw(slave)
    adapter = SlcanAdapter(master, adapter_bus)
    threading.Thread(target=adapter.from_host, daemon=True).start()
    threading.Thread(target=adapter.to_host, daemon=True).start()

    # Boot-up, then pre-operational with the EDS's heartbeat time (0x1017).
    network.send_message(0x700 + args.node_id, [0])
    node.nmt.state = "PRE-OPERATIONAL"

    print(os.ttyname(slave), flush=True)
    sys.stdin.read()  # serve until the test closes our stdin
    network.disconnect()
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception as e:  # noqa: BLE001 - any failure is a failed interop check
        print(f"local_block.py: {type(e).__name__}: {e}", file=sys.stderr)
        sys.exit(1)
