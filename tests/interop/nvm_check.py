#!/usr/bin/env python3
"""Second, independent implementation of strapcal's NVM image (layout version 1).

Written from ``docs/nvm.md`` and section 10 of ``docs/protocol.md`` only. No Rust source was
read. The point is to catch the reference implementation (``drivers/src/nvm/``) and the
documents disagreeing with each other.

Two commands:

``nvm_check.py decode IMAGE``
    Checks the header (magic, layout version, length, CRC-32C), parses every section as
    docs/nvm.md section 3 lays it out, applies the validity rules of section 4, and prints the
    decoded model as one JSON object on stdout. An invalid image gives one line on stderr,
    ``invalid image: <section>: <field> at byte offset <n>: <reason>``, and exit status 2.

``nvm_check.py compensate IMAGE --adc-bits B --full-scale-v V --frames FRAMES_CSV``
    For each CSV row (``sequence,code_0..code_{n-1},status,a_x,a_y,a_z,w_x,w_y,w_z,t_accel,
    t_gyro``: the raw codes of one acquisition and what the firmware sent in its COMPENSATED
    frame), computes docs/nvm.md section 5 in binary64 in the order of its steps, rounds the
    8 outputs to binary32 and compares them with the firmware's: the status must be equal and
    each value equal or at most 1 ULP apart (NaN matches NaN only). Prints a JSON summary on
    stdout. Exit 0 when every frame matches, 1 when one does not ("mismatches" counts
    frames), 2 on an invalid image or a malformed CSV.

Readings taken where the documents leave room are marked "READING:" in the comments.
"""

import argparse
import csv
import json
import math
import struct
import sys

# --------------------------------------------------------------------------------------------
# CRC-32C (Castagnoli, CRC-32/ISCSI): reflected polynomial 0x1EDC6F41 -> 0x82F63B78.

def _crc32c_table():
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1
        table.append(crc)
    return table


_CRC_TABLE = _crc32c_table()


def crc32c(data, crc=0):
    """CRC-32C of ``data``; pass a previous result as ``crc`` to continue over more bytes."""
    crc ^= 0xFFFFFFFF
    for byte in data:
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ byte) & 0xFF]
    return crc ^ 0xFFFFFFFF


assert crc32c(b"123456789") == 0xE3069283, "CRC-32C check value"
assert crc32c(b"6789", crc32c(b"12345")) == 0xE3069283, "CRC-32C continuation"

# --------------------------------------------------------------------------------------------
# Layout constants (docs/nvm.md sections 2 and 3).

MAGIC = b"SCNV"
LAYOUT_VERSION = 1
HEADER_LEN = 16
MAX_IMAGE_LEN = 16384
MAX_CHANNELS = 32

CHANNELS, AXES, ACCELEROMETERS, GYROS, THERMAL, TEMPERATURE_SENSORS, METADATA = range(1, 8)
SECTION_NAMES = {
    CHANNELS: "CHANNELS",
    AXES: "AXES",
    ACCELEROMETERS: "ACCELEROMETERS",
    GYROS: "GYROS",
    THERMAL: "THERMAL",
    TEMPERATURE_SENSORS: "TEMPERATURE_SENSORS",
    METADATA: "METADATA",
}
FIRST_EXTENSION_ID = 0x100

AXIS_NAMES = ("ax", "ay", "az", "gx", "gy", "gz")
GROUP_ACCEL, GROUP_GYRO, GROUP_CHANNELS = 1, 2, 3
SET_KINDS = (1, 2, 3, 4)  # channels, accelerometers, gyros, thermal
MAX_THERMAL_ORDER = 8


class InvalidImage(ValueError):
    """An image refused by docs/nvm.md section 2 or 4; the message names where."""

    def __init__(self, section, field, offset, reason):
        super().__init__(f"{section}: {field} at byte offset {offset}: {reason}")


class Reader:
    """Bounds-checked little-endian reads of ``data[pos:end]``.

    Offsets are absolute (from the start of the image), so every error names the byte where
    the offending field starts.
    """

    def __init__(self, data, pos, end, section):
        self.data = data
        self.pos = pos
        self.end = end
        self.section = section

    def fail(self, field, reason, offset=None):
        raise InvalidImage(self.section, field, self.pos if offset is None else offset, reason)

    def take(self, size, field):
        if self.end - self.pos < size:
            self.fail(field, f"needs {size} bytes, {self.end - self.pos} left in the section")
        start = self.pos
        self.pos += size
        return self.data[start:self.pos]

    def _unpack(self, fmt, field):
        size = struct.calcsize(fmt)
        return struct.unpack(fmt, self.take(size, field))[0]

    def u8(self, field):
        return self._unpack("<B", field)

    def u16(self, field):
        return self._unpack("<H", field)

    def u32(self, field):
        return self._unpack("<I", field)

    def i64(self, field):
        return self._unpack("<q", field)

    def f64(self, field):
        offset = self.pos
        value = self._unpack("<d", field)
        if not math.isfinite(value):
            self.fail(field, f"non-finite f64 ({value!r})", offset)
        return value

    def f64s(self, count, field):
        return [self.f64(f"{field}[{i}]") for i in range(count)]

    def text(self, field):
        offset = self.pos
        length = self.u8(f"{field} length")
        raw = self.take(length, field)
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as err:
            self.fail(field, f"not UTF-8 ({err.reason} at text byte {err.start})", offset)

    def expect_end(self):
        if self.pos != self.end:
            self.fail("end of body", f"{self.end - self.pos} bytes left over")


def matrix(values):
    """Row-major 9 values -> 3 rows of 3."""
    return [values[0:3], values[3:6], values[6:9]]


# --------------------------------------------------------------------------------------------
# Sections (docs/nvm.md section 3). Each parser gets a Reader over exactly the section's body
# and returns a dict; the Reader must be at the end afterwards (no bytes left over).

def parse_channels(r):
    count_at = r.pos
    n = r.u8("count n")
    if n > MAX_CHANNELS:
        # READING: "count n (<= 32, ...)" is a layout rule although section 4 does not list it.
        r.fail("count n", f"{n} channels, at most {MAX_CHANNELS}", count_at)
    channels = []
    for i in range(n):
        offset_v = r.f64(f"channel {i} offset_v")
        gain_at = r.pos
        gain = r.f64(f"channel {i} gain")
        if gain == 0.0:
            r.fail(f"channel {i} gain", "gain of 0", gain_at)
        channels.append({"offset_v": offset_v, "gain": gain, "_gain_at": gain_at})
    return {"channels": channels}


def parse_axes(r):
    axes = []
    for name in AXIS_NAMES:
        channel_at = r.pos
        channel = r.u8(f"{name} channel")
        units_per_v = r.f64(f"{name} units_per_v")
        axes.append({"channel": channel, "units_per_v": units_per_v, "_at": channel_at})
    return {"axes": axes}


def parse_accelerometers(r):
    flags_at = r.pos
    flags = r.u8("flags")
    if flags & ~0x01:
        # READING: "other bits 0" is enforced although section 4 does not list it.
        r.fail("flags", f"unknown flag bits 0x{flags & ~0x01:02X}", flags_at)
    bias = r.f64s(3, "b")
    scale_at = r.pos
    scale = r.f64s(9, "S")
    pendulosity = None
    if flags & 0x01:
        chi = r.f64s(3, "chi")
        perpendicular = []
        for i, axis in enumerate("xyz"):
            at = r.pos
            other = r.u8(f"perpendicular axis of {axis}")
            # READING: "another axis, 0-2": in 0..2 and not the axis itself.
            if other > 2:
                r.fail(f"perpendicular axis of {axis}", f"{other} is not an axis 0-2", at)
            if other == i:
                r.fail(f"perpendicular axis of {axis}", f"{other} is the axis itself", at)
            perpendicular.append(other)
        pendulosity = {"chi_s2_per_m": chi, "perpendicular_axis": perpendicular}
    return {"bias": bias, "S": scale, "pendulosity": pendulosity, "_S_at": scale_at}


def parse_gyros(r):
    bias = r.f64s(3, "b")
    misalignment_at = r.pos
    return {"bias": bias, "M": r.f64s(9, "M"), "G": r.f64s(9, "G"), "_M_at": misalignment_at}


def parse_thermal(r):
    group_at = r.pos
    group = r.u8("group")
    if group not in (GROUP_ACCEL, GROUP_GYRO, GROUP_CHANNELS):
        r.fail("group", f"unknown group {group} (1, 2 or 3)", group_at)
    index_at = r.pos
    index = r.u8("index sensor")
    if index not in (0, 1):
        r.fail("index sensor", f"unknown index sensor {index} (0 or 1)", index_at)
    t0 = r.f64("T0")
    range_at = r.pos
    t_min = r.f64("range min")
    t_max = r.f64("range max")
    if not t_min <= t_max:
        # READING: "(min <= max)" and "(>= 0)" below are enforced as validity rules.
        r.fail("range", f"min {t_min!r} > max {t_max!r}", range_at)
    margin_at = r.pos
    margin = r.f64("margin")
    if not margin >= 0.0:
        r.fail("margin", f"negative margin {margin!r}", margin_at)
    count = r.u16("polynomial count m")
    polynomials = []
    previous = None
    for p in range(count):
        target_at = r.pos
        target = r.u16(f"polynomial {p} target")
        if previous is not None and target <= previous:
            r.fail(f"polynomial {p} target",
                   f"target {target} out of order (after {previous})", target_at)
        previous = target
        order_at = r.pos
        order = r.u8(f"polynomial {p} order q")
        if order > MAX_THERMAL_ORDER:
            r.fail(f"polynomial {p} order q", f"order {order} > {MAX_THERMAL_ORDER}", order_at)
        coefficients = r.f64s(order + 1, f"polynomial {p} c")
        polynomials.append({"target": target, "coefficients": coefficients,
                            "_at": target_at})
    return {"group": group, "index": index, "t0_c": t0, "range_c": [t_min, t_max],
            "margin_c": margin, "polynomials": polynomials,
            "_group_at": group_at, "_index_at": index_at}


def parse_temperature_sensors(r):
    count_at = r.pos
    count = r.u8("count k")
    if count > 2:
        r.fail("count k", f"{count} sensors, at most 2", count_at)
    sensors = []
    seen_roles = set()
    for e in range(count):
        role_at = r.pos
        role = r.u8(f"entry {e} role")
        if role not in (0, 1):
            r.fail(f"entry {e} role", f"unknown role {role} (0 or 1)", role_at)
        if role in seen_roles:
            r.fail(f"entry {e} role", f"duplicate temperature role {role}", role_at)
        seen_roles.add(role)
        channel_at = r.pos
        channel = r.u8(f"entry {e} channel")
        calibrated_at = r.pos
        calibrated = r.u8(f"entry {e} calibrated")
        if calibrated not in (0, 1):
            # READING: only 0 and 1 are defined; anything else is refused.
            r.fail(f"entry {e} calibrated", f"{calibrated} is neither 0 nor 1", calibrated_at)
        v0 = r.f64(f"entry {e} v0")
        order_at = r.pos
        order = r.u8(f"entry {e} order q")
        if order not in (1, 2):
            r.fail(f"entry {e} order q", f"order {order} is not 1 or 2", order_at)
        coefficients = r.f64s(order + 1, f"entry {e} a")
        v_min = r.f64(f"entry {e} range min")
        v_max = r.f64(f"entry {e} range max")
        sensors.append({"role": role, "channel": channel, "calibrated": calibrated == 1,
                        "v0_v": v0, "coefficients": coefficients, "range_v": [v_min, v_max],
                        "_channel_at": channel_at})
    return {"sensors": sensors}


def parse_metadata(r):
    serial_at = r.pos
    serial = r.text("serial")
    if serial == "":
        r.fail("serial", "empty serial", serial_at)
    station_id = r.text("station_id")
    software_version = r.text("software_version")
    calibrated_at = r.text("calibrated_at")
    run_id = r.i64("run_id")
    count = r.u8("set count s")
    sets = []
    seen_kinds = set()
    for s in range(count):
        kind_at = r.pos
        kind = r.u8(f"set {s} kind")
        if kind not in SET_KINDS:
            # READING: only kinds 1-4 are defined; an unknown kind is refused.
            r.fail(f"set {s} kind", f"unknown set kind {kind} (1-4)", kind_at)
        if kind in seen_kinds:
            r.fail(f"set {s} kind", f"duplicate set kind {kind}", kind_at)
        seen_kinds.add(kind)
        set_id = r.i64(f"set {s} set_id")
        set_run_id = r.i64(f"set {s} run_id")
        digest = r.take(32, f"set {s} sha256")
        sets.append({"kind": kind, "set_id": set_id, "run_id": set_run_id,
                     "sha256": digest.hex()})
    return {"serial": serial, "station_id": station_id, "software_version": software_version,
            "calibrated_at": calibrated_at, "run_id": run_id, "sets": sets}


PARSERS = {
    CHANNELS: parse_channels,
    AXES: parse_axes,
    ACCELEROMETERS: parse_accelerometers,
    GYROS: parse_gyros,
    THERMAL: parse_thermal,
    TEMPERATURE_SENSORS: parse_temperature_sensors,
    METADATA: parse_metadata,
}


# --------------------------------------------------------------------------------------------
# Header, section walk and the cross-section rules.

def check_header(data):
    """Section 2: returns (section_count, body_len)."""
    if len(data) < HEADER_LEN:
        raise InvalidImage("header", "length", 0,
                           f"{len(data)} bytes, shorter than the {HEADER_LEN}-byte header")
    magic = data[0:4]
    if magic != MAGIC:
        erased = " (erased slot)" if magic == b"\xff\xff\xff\xff" else ""
        raise InvalidImage("header", "magic", 0, f"magic {magic.hex(' ').upper()}{erased}, "
                           "expected 53 43 4E 56")
    version, section_count, body_len, crc = struct.unpack_from("<HHII", data, 4)
    if version != LAYOUT_VERSION:
        raise InvalidImage("header", "layout_version", 4,
                           f"layout version {version}, expected {LAYOUT_VERSION}")
    if HEADER_LEN + body_len > MAX_IMAGE_LEN:
        raise InvalidImage("header", "body_len", 8, f"image of {HEADER_LEN + body_len} bytes "
                           f"exceeds the {MAX_IMAGE_LEN}-byte slot")
    if HEADER_LEN + body_len != len(data):
        # READING: the image is the whole file; a file longer than 16 + body_len is refused.
        raise InvalidImage("header", "body_len", 8, f"body_len {body_len} but the image has "
                           f"{len(data) - HEADER_LEN} bytes after the header")
    computed = crc32c(data[HEADER_LEN:], crc32c(data[0:12]))
    if computed != crc:
        raise InvalidImage("header", "crc", 12,
                           f"crc 0x{crc:08X}, computed 0x{computed:08X}")
    return section_count, body_len


def walk_sections(data, section_count):
    """Section 3: returns [(number, id, start, body_start, body_end)], after checking that
    the declared sections exactly fill the body."""
    end = len(data)
    pos = HEADER_LEN
    sections = []
    for number in range(section_count):
        where = f"section {number}"
        if end - pos < 6:
            raise InvalidImage(where, "id and len", pos,
                               f"needs 6 bytes, {end - pos} left in the body")
        section_id, length = struct.unpack_from("<HI", data, pos)
        if length > end - pos - 6:
            raise InvalidImage(where, "len", pos + 2,
                               f"section 0x{section_id:02X} of {length} bytes runs past the "
                               f"body ({end - pos - 6} bytes left)")
        sections.append((number, section_id, pos, pos + 6, pos + 6 + length))
        pos += 6 + length
    if pos != end:
        raise InvalidImage("body", "end", pos, f"{end - pos} bytes after the last of "
                           f"{section_count} sections")
    return sections


def decode_image(data):
    """Parses and checks a whole image; returns the model (dict) or raises InvalidImage."""
    section_count, _ = check_header(data)
    model = {"thermal": []}
    where = {}  # section id -> section start, for cross-section errors
    for number, section_id, start, body_start, body_end in walk_sections(data, section_count):
        if section_id >= FIRST_EXTENSION_ID:
            continue  # an extension that does not change the outputs: skipped by its length
        if section_id not in PARSERS:
            raise InvalidImage(f"section {number}", "id", start,
                               f"unknown section id 0x{section_id:02X}")
        name = SECTION_NAMES[section_id]
        reader = Reader(data, body_start, body_end, name)
        parsed = PARSERS[section_id](reader)
        reader.expect_end()
        if section_id == THERMAL:
            for other in model["thermal"]:
                if other["group"] == parsed["group"]:
                    raise InvalidImage(name, "group", parsed["_group_at"],
                                       f"THERMAL group {parsed['group']} repeated")
            model["thermal"].append(parsed)
            continue
        if section_id in where:
            raise InvalidImage(name, "id", start,
                               f"{name} repeated (first at byte offset {where[section_id]})")
        where[section_id] = start
        model[section_id] = parsed
    check_cross_rules(model, where, len(data))
    return model


def check_cross_rules(model, where, image_len):
    """Section 4's rules that need more than one section."""
    for section_id in (CHANNELS, AXES, METADATA):
        if section_id not in model:
            raise InvalidImage(SECTION_NAMES[section_id], "presence", image_len,
                               "mandatory section missing")
    if model["thermal"] and TEMPERATURE_SENSORS not in model:
        raise InvalidImage("TEMPERATURE_SENSORS", "presence", image_len,
                           "mandatory when a THERMAL section is present, missing")
    n = len(model[CHANNELS]["channels"])
    for name, axis in zip(AXIS_NAMES, model[AXES]["axes"]):
        if axis["channel"] >= n:
            raise InvalidImage("AXES", f"{name} channel", axis["_at"],
                               f"channel {axis['channel']} >= channel count {n}")
    sensors = model.get(TEMPERATURE_SENSORS, {"sensors": []})["sensors"]
    for e, sensor in enumerate(sensors):
        if sensor["channel"] >= n:
            raise InvalidImage("TEMPERATURE_SENSORS", f"entry {e} channel",
                               sensor["_channel_at"],
                               f"channel {sensor['channel']} >= channel count {n}")
    roles = {sensor["role"] for sensor in sensors}
    limits = {GROUP_ACCEL: 12, GROUP_GYRO: 21, GROUP_CHANNELS: 2 * n}
    bases = {GROUP_ACCEL: ACCELEROMETERS, GROUP_GYRO: GYROS, GROUP_CHANNELS: CHANNELS}
    for thermal in model["thermal"]:
        group = thermal["group"]
        if bases[group] not in model:
            raise InvalidImage("THERMAL", "group", thermal["_group_at"],
                               f"group {group} without its base section "
                               f"{SECTION_NAMES[bases[group]]}")
        if thermal["index"] not in roles:
            raise InvalidImage("THERMAL", "index sensor", thermal["_index_at"],
                               f"index sensor {thermal['index']} not described in "
                               "TEMPERATURE_SENSORS")
        for p, polynomial in enumerate(thermal["polynomials"]):
            if polynomial["target"] >= limits[group]:
                raise InvalidImage("THERMAL", f"polynomial {p} target", polynomial["_at"],
                                   f"target {polynomial['target']} out of range for group "
                                   f"{group} (< {limits[group]})")


def model_json(model):
    """The decoded model in the JSON shape of the brief (no private "_" keys)."""
    channels = [{"offset_v": c["offset_v"], "gain": c["gain"]}
                for c in model[CHANNELS]["channels"]]
    axes = model[AXES]["axes"]
    accel = model.get(ACCELEROMETERS)
    gyro = model.get(GYROS)
    sensors = model.get(TEMPERATURE_SENSORS, {"sensors": []})["sensors"]
    return {
        "layout_version": LAYOUT_VERSION,
        "channels": channels,
        "axes": {"channel": [a["channel"] for a in axes],
                 "units_per_v": [a["units_per_v"] for a in axes]},
        "accelerometers": None if accel is None else {
            "bias_mps2": accel["bias"],
            "scale_misalignment": matrix(accel["S"]),
            "pendulosity": accel["pendulosity"],
        },
        "gyros": None if gyro is None else {
            "bias_rad_s": gyro["bias"],
            "scale_misalignment": matrix(gyro["M"]),
            "g_sensitivity_rad_s_per_mps2": matrix(gyro["G"]),
        },
        # READING: listed by ascending group, whatever their order in the image.
        "thermal": [{"group": t["group"], "index": t["index"], "t0_c": t["t0_c"],
                     "range_c": t["range_c"], "margin_c": t["margin_c"],
                     "polynomials": [{"target": p["target"],
                                      "coefficients": p["coefficients"]}
                                     for p in t["polynomials"]]}
                    for t in sorted(model["thermal"], key=lambda t: t["group"])],
        "temperature_sensors": [{k: v for k, v in s.items() if not k.startswith("_")}
                                for s in sensors],
        "metadata": model[METADATA],
    }


# --------------------------------------------------------------------------------------------
# Compensation (docs/nvm.md section 5), binary64 throughout.

def div(a, b):
    """a / b with IEEE-754 semantics (Python raises on a zero divisor)."""
    if b != 0.0:
        return a / b
    if math.isnan(a) or a == 0.0:
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


def horner(coefficients, x):
    """c0 + c1 x + ... + cq x^q, by Horner's rule from c_q down."""
    acc = coefficients[-1]
    for c in reversed(coefficients[:-1]):
        acc = acc * x + c
    return acc


def inverse3(m):
    """Section 5.3: cofactors, det along row 0, inverse[i][j] = C_ji / det."""
    c = [[m[(i + 1) % 3][(j + 1) % 3] * m[(i + 2) % 3][(j + 2) % 3]
          - m[(i + 1) % 3][(j + 2) % 3] * m[(i + 2) % 3][(j + 1) % 3]
          for j in range(3)] for i in range(3)]
    det = m[0][0] * c[0][0] + m[0][1] * c[0][1] + m[0][2] * c[0][2]
    return [[div(c[j][i], det) for j in range(3)] for i in range(3)], det


def matvec(m, x):
    """m . x, each row summed left to right."""
    return [m[i][0] * x[0] + m[i][1] * x[1] + m[i][2] * x[2] for i in range(3)]


STATUS_AT_LIMIT = 0x01
STATUS_CLAMPED = 0x02
STATUS_NO_THERMAL = 0x04
STATUS_NO_ACCEL = 0x08
STATUS_NO_GYRO = 0x10


def check_activatable(model):
    """Section 5.3: a board refuses to activate a model whose S or M has det = 0.

    READING: this is not among the reader's rules of section 4, so ``decode`` accepts such an
    image and only ``compensate`` (which plays the board) refuses it. Checked on the constant
    matrices; a thermal S(T) or M(T) that becomes singular yields IEEE inf/NaN outputs.
    """
    for section_id, key in ((ACCELEROMETERS, "S"), (GYROS, "M")):
        if section_id in model:
            _, det = inverse3(matrix(model[section_id][key]))
            if det == 0.0:
                raise InvalidImage(SECTION_NAMES[section_id], key, model[section_id][f"_{key}_at"],
                                   f"det({key}) = 0, a board refuses to activate this model")


def compensate(model, codes, adc_bits, full_scale_v):
    """Section 5 for one acquisition; returns (status, [a_x, a_y, a_z, w_x, w_y, w_z,
    t_accel, t_gyro]) in binary64."""
    status = 0
    scale = 2 ** (adc_bits - 1)
    high, low = scale - 1, -scale
    axes = model[AXES]["axes"]
    sensors = model.get(TEMPERATURE_SENSORS, {"sensors": []})["sensors"]

    # Status bit 0: a code of an axis or (described) temperature channel at the ADC's limit.
    watched = {a["channel"] for a in axes} | {s["channel"] for s in sensors}
    if any(codes[ch] in (high, low) for ch in watched):
        status |= STATUS_AT_LIMIT

    # 1. Nominal volts.
    v = [code * full_scale_v / scale for code in codes]

    # 2. Temperatures per role; a role not described is NaN.
    temperature = [math.nan, math.nan]
    for s in sensors:
        temperature[s["role"]] = horner(s["coefficients"], v[s["channel"]] - s["v0_v"])

    # 3. Parameters: the constants, replaced by the thermal polynomials.
    offsets = [c["offset_v"] for c in model[CHANNELS]["channels"]]
    gains = [c["gain"] for c in model[CHANNELS]["channels"]]
    accel = model.get(ACCELEROMETERS)
    gyro = model.get(GYROS)
    acc_s = list(accel["S"]) if accel else None
    acc_b = list(accel["bias"]) if accel else None
    gyr_m = list(gyro["M"]) if gyro else None
    gyr_b = list(gyro["bias"]) if gyro else None
    gyr_g = list(gyro["G"]) if gyro else None
    if not model["thermal"]:
        status |= STATUS_NO_THERMAL
    for t in model["thermal"]:
        temp = temperature[t["index"]]
        low_t = t["range_c"][0] - t["margin_c"]
        high_t = t["range_c"][1] + t["margin_c"]
        if math.isnan(temp):
            temp = t["t0_c"]
            status |= STATUS_CLAMPED
        elif temp < low_t:
            temp = low_t
            status |= STATUS_CLAMPED
        elif temp > high_t:
            temp = high_t
            status |= STATUS_CLAMPED
        x = temp - t["t0_c"]
        for p in t["polynomials"]:
            value = horner(p["coefficients"], x)
            target = p["target"]
            if t["group"] == GROUP_ACCEL:
                if target < 9:
                    acc_s[target] = value
                else:
                    acc_b[target - 9] = value
            elif t["group"] == GROUP_GYRO:
                if target < 9:
                    gyr_m[target] = value
                elif target < 12:
                    gyr_b[target - 9] = value
                else:
                    gyr_g[target - 12] = value
            else:
                if target % 2 == 0:
                    offsets[target // 2] = value
                else:
                    gains[target // 2] = value

    # 4. Corrected volts; 5. nominal readings.
    u = [div(v[i] - offsets[i], gains[i]) for i in range(len(v))]
    r = [u[a["channel"]] * a["units_per_v"] for a in axes]
    f, w = r[0:3], r[3:6]

    # 6. Accelerometers.
    if accel is None:
        a = f
        status |= STATUS_NO_ACCEL
    else:
        s_inv, _ = inverse3(matrix(acc_s))
        a0 = matvec(s_inv, [f[i] - acc_b[i] for i in range(3)])
        pendulosity = accel["pendulosity"]
        if pendulosity is None:
            a = a0
        else:
            chi, perp = pendulosity["chi_s2_per_m"], pendulosity["perpendicular_axis"]
            q = [chi[i] * a0[i] * a0[perp[i]] for i in range(3)]
            a = matvec(s_inv, [f[i] - acc_b[i] - q[i] for i in range(3)])

    # 7. Gyros.
    if gyro is None:
        omega = w
        status |= STATUS_NO_GYRO
    else:
        m_inv, _ = inverse3(matrix(gyr_m))
        ga = matvec(matrix(gyr_g), a)
        omega = matvec(m_inv, [w[i] - gyr_b[i] - ga[i] for i in range(3)])

    return status, list(a) + list(omega) + temperature


# --------------------------------------------------------------------------------------------
# binary32 rounding and comparison.

def to_f32(x):
    """Round a binary64 to binary32 (round to nearest even), as a Python float."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:  # finite beyond binary32's range: IEEE rounding gives infinity
        return math.copysign(math.inf, x)


def f32_key(x):
    """An integer that orders binary32 values, adjacent values differing by 1 (+0 == -0)."""
    bits = struct.unpack("<I", struct.pack("<f", x))[0]
    return -(bits & 0x7FFFFFFF) if bits & 0x80000000 else bits


def ulp_distance(x, y):
    """ULPs between two binary32 values; 0 for two NaN, None for NaN against a number."""
    if math.isnan(x) or math.isnan(y):
        return 0 if math.isnan(x) and math.isnan(y) else None
    return abs(f32_key(x) - f32_key(y))


def json_number(x):
    """A float for JSON, or its text when it is not finite (strict JSON has no NaN)."""
    return x if math.isfinite(x) else repr(x)


OUTPUT_NAMES = ("a_x", "a_y", "a_z", "w_x", "w_y", "w_z", "t_accel", "t_gyro")


class CsvError(ValueError):
    pass


def read_frames(path, n):
    """Yields (line, sequence, codes, status, values) of the frames CSV."""
    header = ["sequence"] + [f"code_{i}" for i in range(n)] + ["status"] + list(OUTPUT_NAMES)
    with open(path, newline="", encoding="utf-8") as handle:
        rows = csv.reader(handle)
        first = next(rows, None)
        if first is None:
            raise CsvError(f"{path}: line 1: empty file, expected the header row")
        if [c.strip() for c in first] != header:
            raise CsvError(f"{path}: line 1: header {','.join(first)!r}, expected "
                           f"{','.join(header)!r} for an image of {n} channels")
        for row in rows:
            line = rows.line_num
            if len(row) != len(header):
                raise CsvError(f"{path}: line {line}: {len(row)} columns, expected "
                               f"{len(header)}")
            yield (line, parse_int(row[0], "sequence", path, line),
                   [parse_int(row[1 + i], f"code_{i}", path, line) for i in range(n)],
                   parse_int(row[1 + n], "status", path, line),
                   [parse_float(row[2 + n + k], name, path, line)
                    for k, name in enumerate(OUTPUT_NAMES)])


def parse_int(text, column, path, line):
    try:
        return int(text.strip(), 10)
    except ValueError:
        raise CsvError(f"{path}: line {line}: {column} {text!r} is not an integer") from None


def parse_float(text, column, path, line):
    try:
        return to_f32(float(text.strip()))
    except ValueError:
        raise CsvError(f"{path}: line {line}: {column} {text!r} is not a number") from None


def run_compensate(model, adc_bits, full_scale_v, frames_path):
    n = len(model[CHANNELS]["channels"])
    limit = 2 ** (adc_bits - 1)
    frames = mismatches = max_ulp = 0
    first_mismatch = None
    max_abs = {name: 0.0 for name in OUTPUT_NAMES}
    for line, sequence, codes, fw_status, fw_values in read_frames(frames_path, n):
        for i, code in enumerate(codes):
            if not -limit <= code <= limit - 1:
                raise CsvError(f"{frames_path}: line {line}: code_{i} {code} outside the "
                               f"{adc_bits}-bit ADC range")
        frames += 1
        status, values = compensate(model, codes, adc_bits, full_scale_v)
        ours = [to_f32(x) for x in values]
        bad_fields = []
        for name, mine, theirs in zip(OUTPUT_NAMES, ours, fw_values):
            ulp = ulp_distance(mine, theirs)
            if ulp is not None:
                max_ulp = max(max_ulp, ulp)
            if math.isfinite(mine) and math.isfinite(theirs):
                max_abs[name] = max(max_abs[name], abs(mine - theirs))
            elif not (mine == theirs or (math.isnan(mine) and math.isnan(theirs))):
                max_abs[name] = math.inf
            if ulp is None or ulp > 1:
                bad_fields.append(name)
        if status != fw_status or bad_fields:
            mismatches += 1
            if first_mismatch is None:
                first_mismatch = {
                    "line": line,
                    "sequence": sequence,
                    "status": {"computed": status, "firmware": fw_status},
                    "mismatched": (["status"] if status != fw_status else []) + bad_fields,
                    "values": {name: {"computed": json_number(mine),
                                      "firmware": json_number(theirs),
                                      "ulp": ulp_distance(mine, theirs),
                                      "binary64": json_number(exact)}
                               for name, mine, theirs, exact
                               in zip(OUTPUT_NAMES, ours, fw_values, values)},
                }
    return {"frames": frames, "max_ulp": max_ulp, "mismatches": mismatches,
            "first_mismatch": first_mismatch,
            "max_abs_diff": {k: json_number(v) for k, v in max_abs.items()}}


# --------------------------------------------------------------------------------------------

def load_model(path):
    try:
        with open(path, "rb") as handle:
            data = handle.read()
    except OSError as err:
        fail(f"cannot read {path}: {err.strerror}")
    return decode_image(data)


def fail(message):
    print(message, file=sys.stderr)
    sys.exit(2)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    decode = commands.add_parser("decode", help="check an image and print it as JSON")
    decode.add_argument("image")
    comp = commands.add_parser("compensate", help="compare firmware COMPENSATED frames")
    comp.add_argument("image")
    comp.add_argument("--adc-bits", type=int, required=True)
    comp.add_argument("--full-scale-v", type=float, required=True)
    comp.add_argument("--frames", required=True)
    args = parser.parse_args(argv)

    try:
        model = load_model(args.image)
        if args.command == "decode":
            print(json.dumps(model_json(model)))
            return 0
        check_activatable(model)
    except InvalidImage as err:
        fail(f"invalid image: {err}")

    if not 2 <= args.adc_bits <= 32:
        fail(f"--adc-bits {args.adc_bits}: expected 2 to 32")
    if not math.isfinite(args.full_scale_v):
        fail(f"--full-scale-v {args.full_scale_v!r}: expected a finite number")
    try:
        summary = run_compensate(model, args.adc_bits, args.full_scale_v, args.frames)
    except CsvError as err:
        fail(str(err))
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        fail(f"{args.frames}: {err}")
    print(json.dumps(summary))
    return 0 if summary["mismatches"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
