#!/usr/bin/env python3
"""Read strapcal's simulated block with python-canopen, an independent CANopen stack.

The block (``strapcal mock-board --can-slcan-pty``) sits behind a simulated slcan adapter on
a pty. This script opens that pty with python-can's own slcan interface and drives the node
with python-canopen's ``RemoteNode`` (SDO client, NMT, PDO decoding) built from the shipped
EDS, ``docs/strapcal-block.eds``. Nothing CANopen-specific is written here: if either side
deviates from CiA 301 framing, python-canopen raises and the script exits non-zero.

What it does, in order:

1. NMT state from the node's heartbeat (pre-operational after boot-up);
2. SDO uploads of 0x1018:1-4 (identity), 0x2000 (serial text), 0x100A, 0x2001, 0x2002;
3. SDO downloads of the configuration (0x2100) and input selection (0x2101), read back;
4. segmented SDO downloads of the coefficient table 0x2200:1-n, commit with 0x2201 "save",
   segmented uploads read back (REAL64 pairs);
5. the TPDO mapping, from the EDS and over SDO (python-canopen's ``tpdo.read``);
6. NMT start, heartbeat operational, stream start (0x2102 = 1), ``--sets`` sample sets of
   TPDOs decoded by python-canopen's PDO maps, stream stop.

With ``--model-only`` it only reads the block's model back (protocol v2 over CANopen,
docs/protocol.md §9.6): segmented uploads of the active image 0x2400:3 and of the slot status
0x2400:4, printed in hex.

With ``--compensated`` it only streams compensated outputs (docs/protocol.md §9.7): output
mode 0x2103 = 1, the TPDO mapping read over SDO (it changes with the mode), ``--sets``
samples decoded by python-canopen's PDO maps (REAL32 and INTEGER16 as the EDS types them),
then raw output again.

Prints one JSON object with everything read on stdout.
"""

import argparse
import json
import struct
import sys
import threading
import time

try:
    import can
    import canopen
except ImportError as e:  # pragma: no cover - environment problem
    print(f"read_block.py: {e}; install tests/interop/requirements.txt", file=sys.stderr)
    sys.exit(2)


def coefficient_values(channels):
    """The (offset_v, gain) pairs written to the block: distinct, with full-width mantissas."""
    return [(-1.0e-4 * (i + 1) + 1.0 / 3.0 * 1e-6, 1.0 + 1.25e-5 * (i + 1) + 3.141592653589793e-9)
            for i in range(channels)]


def mapping(node):
    """The four TPDO maps as python-canopen holds them."""
    return [{"cob_id": m.cob_id, "enabled": m.enabled, "trans_type": m.trans_type,
             "entries": [[v.index, v.subindex, v.length] for v in m.map]}
            for m in (node.tpdo[k] for k in range(1, 5))]


def stream(node, frames_wanted, timeout):
    """Starts the stream, collects ``frames_wanted`` TPDOs as [number 1..4, values], stops."""
    frames = []
    enough = threading.Event()

    def on_tpdo(pdo_map):
        if enough.is_set():
            return
        k = (pdo_map.cob_id - node.id) // 0x100  # TPDO number 1..4
        frames.append([k, [v.raw for v in pdo_map.map]])
        if len(frames) >= frames_wanted:
            enough.set()

    for k in range(1, 5):
        node.tpdo[k].add_callback(on_tpdo)
    node.sdo[0x2102].raw = 1
    if not enough.wait(timeout):
        raise RuntimeError(f"only {len(frames)} TPDOs within {timeout} s")
    node.sdo[0x2102].raw = 0
    return frames


def compensated(node, args, out):
    """Compensated output: the mapping over SDO, ``args.sets`` samples, raw output again."""
    node.sdo[0x2103].raw = 1
    node.tpdo.read()
    out["output_mode"] = node.sdo[0x2103].raw
    out["tpdo_mapping_sdo"] = mapping(node)
    node.sdo[0x2100][1].raw = args.rate
    node.sdo[0x2100][2].raw = args.mask
    node.sdo[0x2101][1].raw = args.mask
    node.sdo[0x2101][2].raw = args.input
    node.nmt.state = "OPERATIONAL"
    frames = stream(node, 4 * args.sets, args.timeout)
    node.sdo[0x2103].raw = 0
    out["output_mode_after"] = node.sdo[0x2103].raw
    samples = []
    for i in range(0, len(frames) - len(frames) % 4, 4):
        group = frames[i:i + 4]
        if [f[0] for f in group] != [1, 2, 3, 4]:
            raise RuntimeError(f"TPDOs {[f[0] for f in group]} do not form one sample (frame {i})")
        (ax, ay), (az, wx), (wy, wz), (counter, status, t_accel, t_gyro) = (f[1] for f in group)
        samples.append({"counter": counter, "status": status,
                        "accel_mps2": [ax, ay, az], "rate_rad_s": [wx, wy, wz],
                        "temperature_centi_c": [t_accel, t_gyro]})
    out["compensated"] = samples


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--channel", required=True, help="slcan adapter path, e.g. /dev/pts/3")
    parser.add_argument("--bitrate", type=int, default=500000, help="CAN bitrate, bit/s")
    parser.add_argument("--node-id", type=int, default=5, help="CANopen node id of the block")
    parser.add_argument("--eds", required=True, help="the block's EDS file")
    parser.add_argument("--rate", type=int, default=2000, help="sample rate to configure, Hz")
    parser.add_argument("--mask", type=lambda s: int(s, 0), default=0xFF, help="channel mask")
    parser.add_argument("--input", type=int, default=1, help="input: 0 sensor, 1 zero, 2 reference")
    parser.add_argument("--sets", type=int, default=100, help="sample sets to receive")
    parser.add_argument("--model-only", action="store_true",
                        help="only read the active model image and the slot status (0x2400)")
    parser.add_argument("--compensated", action="store_true",
                        help="only stream --sets compensated samples (0x2103, 0x2310-0x2313)")
    parser.add_argument("--timeout", type=float, default=20.0,
                        help="seconds to wait for heartbeats, SDO answers and TPDOs")
    args = parser.parse_args()

    bus = can.Bus(interface="slcan", channel=args.channel, bitrate=args.bitrate,
                  sleep_after_open=0.05)
    network = canopen.Network(bus)
    network.connect()  # bus already given: starts the notifier
    try:
        node = network.add_node(args.node_id, args.eds)
        # The adapter is a pty, and while streaming the SDO answer queues behind TPDOs.
        node.sdo.RESPONSE_TIMEOUT = args.timeout
        out = {"node_id": node.id}

        out["state_before_start"] = node.nmt.wait_for_heartbeat(timeout=args.timeout)
        if args.model_only:
            out["active_image_hex"] = bytes(node.sdo[0x2400][3].raw).hex()
            out["model_status_hex"] = bytes(node.sdo[0x2400][4].raw).hex()
            print(json.dumps(out))
            return 0
        if args.compensated:
            compensated(node, args, out)
            print(json.dumps(out))
            return 0

        identity = node.sdo[0x1018]
        out["identity"] = {
            "vendor_id": identity[1].raw,
            "product_code": identity[2].raw,
            "revision": identity[3].raw,
            "serial_number": identity[4].raw,
        }
        out["serial_text"] = node.sdo[0x2000].raw
        out["software_version"] = node.sdo[0x100A].raw
        out["device_name"] = node.sdo[0x1008].raw
        info = node.sdo[0x2001]
        out["board_info"] = {
            "protocol_version": info[1].raw,
            "channel_count": info[2].raw,
            "adc_bits": info[3].raw,
            "adc_full_scale_v": info[4].raw,
            "max_sample_rate_hz": info[5].raw,
        }
        channels = out["board_info"]["channel_count"]
        out["channel_names"] = [node.sdo[0x2002][i].raw for i in range(1, channels + 1)]

        # Configuration and input selection: writing sub 2 applies both subs.
        node.sdo[0x2100][1].raw = args.rate
        node.sdo[0x2100][2].raw = args.mask
        node.sdo[0x2101][1].raw = args.mask
        node.sdo[0x2101][2].raw = args.input
        out["configuration"] = {"sample_rate_hz": node.sdo[0x2100][1].raw,
                                "channel_mask": node.sdo[0x2100][2].raw}
        out["input_selection"] = {"channel_mask": node.sdo[0x2101][1].raw,
                                  "input": node.sdo[0x2101][2].raw}

        # Coefficient table: 16-byte entries, so segmented transfers both ways.
        written = [struct.pack("<dd", o, g) for o, g in coefficient_values(channels)]
        out["nvm_channels_before"] = node.sdo[0x2200][0].raw
        for sub, data in enumerate(written, start=1):
            node.sdo[0x2200][sub].raw = data
        node.sdo[0x2201].raw = 0x65766173  # "save"
        out["nvm_channels_after"] = node.sdo[0x2200][0].raw
        read = [bytes(node.sdo[0x2200][sub].raw) for sub in range(1, channels + 1)]
        out["coefficients_written_hex"] = [d.hex() for d in written]
        out["coefficients_read_hex"] = [d.hex() for d in read]
        out["coefficients_read"] = [list(struct.unpack("<dd", d)) for d in read]

        # TPDO mapping: as the EDS gives it, then as the node reports it over SDO (last, so
        # the maps decode by what the node says).
        node.tpdo.read(from_od=True)
        out["tpdo_mapping_eds"] = mapping(node)
        node.tpdo.read()
        out["tpdo_mapping_sdo"] = mapping(node)

        tpdos_per_set = (bin(args.mask).count("1") + 1) // 2
        node.nmt.state = "OPERATIONAL"
        out["state_after_start"] = node.nmt.wait_for_heartbeat(timeout=args.timeout)
        frames = [[k, values[0], values[1:]]
                  for k, values in stream(node, args.sets * tpdos_per_set, args.timeout)]
        out["stream_control_after_stop"] = node.sdo[0x2102].raw

        # Sample sets: TPDOs 1..n with one counter each, counters consecutive.
        sets = []
        for i in range(0, len(frames) - len(frames) % tpdos_per_set, tpdos_per_set):
            group = frames[i:i + tpdos_per_set]
            numbers = [f[0] for f in group]
            counters = {f[1] for f in group}
            if numbers != list(range(1, tpdos_per_set + 1)) or len(counters) != 1:
                raise RuntimeError(f"TPDOs {numbers} with counters {sorted(counters)} "
                                   f"do not form one sample set (frame {i})")
            sets.append({"counter": group[0][1], "codes": [c for f in group for c in f[2]]})
        out["sample_sets"] = sets
        print(json.dumps(out))
    finally:
        network.disconnect()
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception as e:  # noqa: BLE001 - any failure is a failed interop check
        print(f"read_block.py: {type(e).__name__}: {e}", file=sys.stderr)
        sys.exit(1)
