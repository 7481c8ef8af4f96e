"""The USB word streams of iniVation cameras (DVS128, DAVIS, DVXplorer): decoders and encoders.

These are the bytes a camera sends on its bulk IN endpoint, before libcaer turns them into event
packets. Layouts follow libcaer's translators (``src/dvs128.c``, ``src/davis_common.h``,
``src/dvxplorer.c``, ``src/timestamps.h``); all words are little-endian.

**DVS128** (endpoint 0x86): 4-byte words, uint16 address then uint16 timestamp.

* byte 3 bit 7 (timestamp bit 15) set: timestamp wrap, ``wrap_add += 2**14``; when ``wrap_add`` already
  is ``2**31 - 2**14`` it is a *big wrap* instead: ``wrap_add = 0``, ``overflow += 1``.
* byte 3 bit 6 (timestamp bit 14) set: timestamp reset.
* otherwise an event at ``t = overflow << 31 | (wrap_add + ts)`` (14-bit ``ts``); address bit 15 set:
  external sync (trigger kind 2, rising edge); else ``x = 127 - addr[7:1]``, ``y = 127 - addr[14:8]``,
  polarity ``ON = (addr[0] == 0)``: both axes and the polarity are inverted on the wire.

**DAVIS** (FX2 / FX3, endpoint 0x82) and **DVXplorer** (endpoint 0x82): 16-bit words.

* bit 15 set: timestamp, ``current = wrap_add + word[14:0]``.
* otherwise ``code = word[14:12]``, ``data = word[11:0]``:
  0 special (``data``: 1 timestamp reset, 2/3/4 external input falling / rising / pulse, 5 IMU start,
  7 IMU end, 16/17 generator falling / rising edge; DAVIS only: 8/9 APS global / rolling shutter frame
  start, 10 frame end, 11/12 reset / signal column start, 13 column end, 14/15 exposure start / end);
  5 misc-8 (``data[11:8]`` 0: one IMU data byte, 3: IMU scale configuration; DAVIS 1/2: APS ROI bytes);
  6 misc-10 (DAVIS exposure bits); 7 timestamp wrap, ``wrap_add += 2**15 * data`` (a sum beyond
  ``2**31 - 1`` is a big wrap: ``wrap_add = sum - 2**31``, ``overflow += 1``).
  DAVIS: 1 row address ``y = data``; 2 / 3 column address ``x = data``: an OFF / ON event at the last
  row; 4 an APS ADC sample.
  DVXplorer: 1 column address ``x = data[9:0]`` (bit 11: start of a readout frame, trigger kind 18);
  4 group addresses: ``g1 = 8 * data[5:0]``, ``g2 = g1 -+ 8 * data[10:6]`` (bit 11: minus);
  3 / 2: eight pixels of group 1 / 2 at column ``x``, one event at ``y = g + i`` for each set bit i of
  ``data[7:0]``, polarity ``ON = (data[8] == 0)``.
* IMU samples: start, a scale configuration, 14 data bytes (big-endian int16 pairs), end; the sample's time
  is the time at its end word. DAVIS (InvenSense MPU): ``accel_fs = cfg[3:2]``, ``gyro_fs = cfg[1:0]``,
  ``LSB/g = 65536 / (4 * 2**accel_fs)``, ``LSB/(deg/s) = 65536 / (500 * 2**gyro_fs)``, data order ax ay az
  temp gx gy gz, temperature ``raw / 340 + 35`` C. DVXplorer (Bosch BMI160): ``accel_fs = cfg[4:3]``,
  ``gyro_fs = cfg[2:0]``, ``LSB/(deg/s) = 65536 / (250 * 2**(4 - gyro_fs))``, data order ay ax az temp gy gx
  gz (the chip is mounted rotated), temperature ``raw / 512 + 23`` C. A sample whose byte count is wrong at
  its end is dropped and counted.

Decoded times are int64 microseconds, ``overflow << 31 | current``. **Timestamp resets** (the device's
counter restarting at 0, at start-up or mid-stream): the output time continues from the last time already
emitted (``offset = last time``), so the stream never goes backwards; the reset is reported as a trigger of
kind 1 (libcaer ``TIMESTAMP_RESET``) at that time and counted. What the device does not report (the time
between the last event before a reset and the reset) is lost.

**APS frames** (DAVIS) are counted and dropped, not decoded: ADC samples are counted in ``aps_samples``,
complete frames in ``aps_frames``; frame start / end and exposure start / end become triggers (kinds 14-17).
Other dropped words are counted by reason (see ``COUNTERS``). Trigger kinds are libcaer's special event
types (``encoders/codecs/libcaer.py`` ``SPECIAL_TYPES``).

The encoders write the exact word stream a camera would send for given events, IMU samples and triggers
(``encode_dvs128``, ``encode_davis``, ``encode_dvxplorer``): a timestamp reset first, then for every item
the wrap and timestamp words that bring the device clock to its time, then its words, so that the decoder
returns the same events in the same order. They back the device emulator (``hw/usb/emulator.py``).
"""
from __future__ import annotations

import numba
import numpy as np

from ..events import EVENT_DTYPE
from ..recording import IMU_DTYPE, TRIGGER_DTYPE

# ------------------------------------------------------------------------------------------ constants
DVS128_WRAP = 1 << 14
DAVIS_WRAP = 1 << 15
BIG_WRAP = 1 << 31
MAX_WRAP_MULTIPLIER = 0xFFF

# trigger kinds (libcaer caer_special_event_types)
K_RESET, K_IN_RISE, K_IN_FALL, K_IN_PULSE = 1, 2, 3, 4
K_GEN_RISE, K_GEN_FALL = 12, 13
K_APS_START, K_APS_END, K_EXP_START, K_EXP_END, K_READOUT_START = 14, 15, 16, 17, 18

# device word special codes for the trigger kinds the encoder can write (DAVIS / DVXplorer)
_SPECIAL_OF_KIND = {K_IN_FALL: 2, K_IN_RISE: 3, K_IN_PULSE: 4, K_GEN_FALL: 16, K_GEN_RISE: 17}

# decoder state (int64 vector)
(S_WRAP_ADD, S_OVERFLOW, S_CURRENT, S_OFFSET, S_LAST_OUT, S_LAST_Y, S_LAST_X, S_G1, S_G2,
 S_IMU_COUNT, S_IMU_TYPE, S_IMU_TMP, S_IMU_IGNORE, S_ACCEL_FS, S_GYRO_FS, S_IN_FRAME) = range(16)
STATE_LEN = 16
# decoder parameters (int64 vector)
P_WIDTH, P_HEIGHT, P_INVERT_XY, P_IMU_FLIP, P_IMU_KIND = range(5)
PARAMS_LEN = 5
IMU_MPU6X50, IMU_MPU9250, IMU_BMI160 = 0, 1, 2

COUNTERS = ("out_of_range", "unknown_word", "reserved_special", "timestamp_resets", "wraps", "big_wraps",
            "imu_incomplete", "aps_samples", "aps_frames", "aps_other", "misc_other")
(C_OUT_OF_RANGE, C_UNKNOWN, C_RESERVED, C_RESETS, C_WRAPS, C_BIG_WRAPS, C_IMU_BAD, C_APS_SAMPLES,
 C_APS_FRAMES, C_APS_OTHER, C_MISC) = range(len(COUNTERS))

IMU_TYPE_TEMP, IMU_TYPE_GYRO, IMU_TYPE_ACCEL = 1, 2, 4
IMU_BYTES = 14
_IMU_AX, _IMU_AY, _IMU_AZ, _IMU_TEMP, _IMU_GX, _IMU_GY, _IMU_GZ = range(7)


# ------------------------------------------------------------------------------------ shared helpers
@numba.njit(cache=True, nogil=True, inline="always")
def _now(state):
    return ((state[S_OVERFLOW] << 31) | state[S_CURRENT]) + state[S_OFFSET]


@numba.njit(cache=True, nogil=True, inline="always")
def _stamp(state):
    """The output time of the current word, never below the last one emitted."""
    t = _now(state)
    if t < state[S_LAST_OUT]:
        t = state[S_LAST_OUT]
    state[S_LAST_OUT] = t
    return t


@numba.njit(cache=True, nogil=True, inline="always")
def _reset_clock(state, counts):
    """Device timestamp reset: the counter restarts at 0, the output time continues from the last one."""
    state[S_OFFSET] = state[S_LAST_OUT]
    state[S_WRAP_ADD] = 0
    state[S_OVERFLOW] = 0
    state[S_CURRENT] = 0
    state[S_IMU_IGNORE] = 1
    counts[C_RESETS] += 1


@numba.njit(cache=True, nogil=True, inline="always")
def _wrap16(state, counts, multiplier):
    """DAVIS / DVXplorer wrap word; returns True on a big wrap (libcaer handleTimestampWrapNewLogic)."""
    s = state[S_WRAP_ADD] + DAVIS_WRAP * multiplier
    counts[C_WRAPS] += 1
    if s > BIG_WRAP - 1:
        state[S_WRAP_ADD] = s - BIG_WRAP
        state[S_OVERFLOW] += 1
        state[S_CURRENT] = state[S_WRAP_ADD]
        state[S_IMU_IGNORE] = 1
        counts[C_BIG_WRAPS] += 1
        return True
    state[S_WRAP_ADD] = s
    state[S_CURRENT] = s
    return False


@numba.njit(cache=True, nogil=True, inline="always")
def _trigger(trig, nt, t, kind):
    trig[nt].t = t
    trig[nt].kind = kind
    trig[nt].value = 0
    return nt + 1


@numba.njit(cache=True, nogil=True)
def _imu_byte(state, cur, params, b):
    """One IMU data byte into the sample being assembled (libcaer's count / skip rules)."""
    count = state[S_IMU_COUNT]
    kind = params[P_IMU_KIND]
    if count % 2 == 0:
        state[S_IMU_TMP] = b
    elif count <= 13:
        raw = (state[S_IMU_TMP] << 8) | b
        if raw >= 32768:
            raw -= 65536
        flip = params[P_IMU_FLIP]
        fx = -1.0 if flip & 4 else 1.0
        fy = -1.0 if flip & 2 else 1.0
        fz = -1.0 if flip & 1 else 1.0
        afs = state[S_ACCEL_FS]
        gfs = state[S_GYRO_FS]
        a_lsb = 65536.0 / (4.0 * (1 << afs))
        if kind == IMU_BMI160:
            g_lsb = 65536.0 / (250.0 * (1 << (4 - gfs)))
        else:
            g_lsb = 65536.0 / (500.0 * (1 << gfs))
        typ = state[S_IMU_TYPE]
        if count == 1:   # BMI160 is mounted rotated: its first axis is the camera's y
            if kind == IMU_BMI160:
                cur[_IMU_AY] = fy * raw / a_lsb
            else:
                cur[_IMU_AX] = fx * raw / a_lsb
        elif count == 3:
            if kind == IMU_BMI160:
                cur[_IMU_AX] = fx * raw / a_lsb
            else:
                cur[_IMU_AY] = fy * raw / a_lsb
        elif count == 5:
            cur[_IMU_AZ] = fz * raw / a_lsb
            if not typ & IMU_TYPE_TEMP:
                count += 2 if typ & IMU_TYPE_GYRO else 8
        elif count == 7:
            if kind == IMU_BMI160:
                cur[_IMU_TEMP] = raw / 512.0 + 23.0
            elif kind == IMU_MPU9250:
                cur[_IMU_TEMP] = raw / 333.87 + 21.0
            else:
                cur[_IMU_TEMP] = raw / 340.0 + 35.0
            if not typ & IMU_TYPE_GYRO:
                count += 6
        elif count == 9:
            if kind == IMU_BMI160:
                cur[_IMU_GY] = fy * raw / g_lsb
            else:
                cur[_IMU_GX] = fx * raw / g_lsb
        elif count == 11:
            if kind == IMU_BMI160:
                cur[_IMU_GX] = fx * raw / g_lsb
            else:
                cur[_IMU_GY] = fy * raw / g_lsb
        elif count == 13:
            cur[_IMU_GZ] = fz * raw / g_lsb
    state[S_IMU_COUNT] = count + 1


@numba.njit(cache=True, nogil=True)
def _imu_config(state, cur, params, data):
    if params[P_IMU_KIND] == IMU_BMI160:
        state[S_ACCEL_FS] = (data >> 3) & 3
        state[S_GYRO_FS] = data & 7
    else:
        state[S_ACCEL_FS] = (data >> 2) & 3
        state[S_GYRO_FS] = data & 3
    typ = (data >> 5) & 7
    state[S_IMU_TYPE] = typ
    if typ & IMU_TYPE_ACCEL:
        state[S_IMU_COUNT] = 0
    elif typ & IMU_TYPE_TEMP:
        state[S_IMU_COUNT] = 6
    elif typ & IMU_TYPE_GYRO:
        state[S_IMU_COUNT] = 8
    else:
        state[S_IMU_COUNT] = IMU_BYTES


@numba.njit(cache=True, nogil=True)
def _imu_end(state, cur, imu, ni, counts):
    """IMU end word: write the assembled sample at the current time (if complete)."""
    if state[S_IMU_COUNT] != IMU_BYTES:
        counts[C_IMU_BAD] += 1
        return ni
    imu[ni].t = _stamp(state)
    imu[ni].ax = cur[_IMU_AX]
    imu[ni].ay = cur[_IMU_AY]
    imu[ni].az = cur[_IMU_AZ]
    imu[ni].gx = cur[_IMU_GX]
    imu[ni].gy = cur[_IMU_GY]
    imu[ni].gz = cur[_IMU_GZ]
    imu[ni].temp = cur[_IMU_TEMP]
    imu[ni].mx = np.nan
    imu[ni].my = np.nan
    imu[ni].mz = np.nan
    return ni + 1


@numba.njit(cache=True, nogil=True)
def _common_special(data, state, cur, imu, ni, trig, nt, counts):
    """Special words DAVIS and DVXplorer share; returns (ni, nt, handled)."""
    if data == 1:
        _reset_clock(state, counts)
        nt = _trigger(trig, nt, _stamp(state), K_RESET)
    elif data == 2:
        nt = _trigger(trig, nt, _stamp(state), K_IN_FALL)
    elif data == 3:
        nt = _trigger(trig, nt, _stamp(state), K_IN_RISE)
    elif data == 4:
        nt = _trigger(trig, nt, _stamp(state), K_IN_PULSE)
    elif data == 5:
        state[S_IMU_IGNORE] = 0
        state[S_IMU_COUNT] = 0
        state[S_IMU_TYPE] = 0
        for k in range(7):
            cur[k] = 0.0
    elif data == 7:
        if not state[S_IMU_IGNORE]:
            ni = _imu_end(state, cur, imu, ni, counts)
    elif data == 16:
        nt = _trigger(trig, nt, _stamp(state), K_GEN_FALL)
    elif data == 17:
        nt = _trigger(trig, nt, _stamp(state), K_GEN_RISE)
    elif data == 0:
        counts[C_RESERVED] += 1
    else:
        return ni, nt, False
    return ni, nt, True


@numba.njit(cache=True, nogil=True)
def _misc8(data, state, cur, params, counts):
    code = (data >> 8) & 0xF
    b = data & 0xFF
    if code == 0:
        if not state[S_IMU_IGNORE]:
            _imu_byte(state, cur, params, b)
    elif code == 3:
        if not state[S_IMU_IGNORE]:
            _imu_config(state, cur, params, data)
    elif code == 1 or code == 2:
        counts[C_APS_OTHER] += 1   # APS region-of-interest bytes (frames are not decoded)
    else:
        counts[C_MISC] += 1


# ------------------------------------------------------------------------------------------ DVS128
@numba.njit(cache=True, nogil=True)
def _dvs128_run(words, start, ev, trig, state, counts):
    """Decode 32-bit DVS128 words from ``start`` while room is left; returns (events, triggers, next)."""
    ne = 0
    nt = 0
    i = start
    n = words.shape[0]
    cap_e = ev.shape[0]
    cap_t = trig.shape[0]
    while i < n and ne < cap_e and nt < cap_t:
        w = np.int64(words[i])
        i += 1
        ts = (w >> 16) & 0xFFFF
        if ts & 0x8000:
            if state[S_WRAP_ADD] == BIG_WRAP - DVS128_WRAP:
                state[S_WRAP_ADD] = 0
                state[S_OVERFLOW] += 1
                counts[C_BIG_WRAPS] += 1
            else:
                state[S_WRAP_ADD] += DVS128_WRAP
            state[S_CURRENT] = state[S_WRAP_ADD]
            counts[C_WRAPS] += 1
        elif ts & 0x4000:
            _reset_clock(state, counts)
            nt = _trigger(trig, nt, _stamp(state), K_RESET)
        else:
            addr = w & 0xFFFF
            state[S_CURRENT] = state[S_WRAP_ADD] + ts
            t = _stamp(state)
            if addr & 0x8000:
                nt = _trigger(trig, nt, t, K_IN_RISE)
            else:
                ev[ne].t = t
                ev[ne].x = 127 - ((addr >> 1) & 0x7F)
                ev[ne].y = 127 - ((addr >> 8) & 0x7F)
                ev[ne].p = 1 - (addr & 1)
                ne += 1
    return ne, nt, i


# ------------------------------------------------------------------------------------------- DAVIS
@numba.njit(cache=True, nogil=True)
def _davis_special(data, state, cur, imu, ni, trig, nt, counts):
    ni, nt, done = _common_special(data, state, cur, imu, ni, trig, nt, counts)
    if done:
        return ni, nt
    if data == 8 or data == 9:
        state[S_IN_FRAME] = 1
        nt = _trigger(trig, nt, _stamp(state), K_APS_START)
    elif data == 10:
        if state[S_IN_FRAME]:
            counts[C_APS_FRAMES] += 1
        state[S_IN_FRAME] = 0
        nt = _trigger(trig, nt, _stamp(state), K_APS_END)
    elif data == 14:
        nt = _trigger(trig, nt, _stamp(state), K_EXP_START)
    elif data == 15:
        nt = _trigger(trig, nt, _stamp(state), K_EXP_END)
    elif data == 11 or data == 12 or data == 13:
        counts[C_APS_OTHER] += 1
    else:
        counts[C_UNKNOWN] += 1
    return ni, nt


@numba.njit(cache=True, nogil=True)
def _davis_run(words, start, ev, imu, trig, state, cur, params, counts):
    """Decode 16-bit DAVIS words from ``start`` while room is left; returns (events, imu, triggers, next)."""
    ne = 0
    ni = 0
    nt = 0
    i = start
    n = words.shape[0]
    width = params[P_WIDTH]
    height = params[P_HEIGHT]
    invert = params[P_INVERT_XY]
    while i < n and ne < ev.shape[0] and ni < imu.shape[0] and nt < trig.shape[0]:
        w = np.int64(words[i])
        i += 1
        if w & 0x8000:
            state[S_CURRENT] = state[S_WRAP_ADD] + (w & 0x7FFF)
            continue
        code = (w >> 12) & 7
        data = w & 0xFFF
        if code == 1:
            if data < (width if invert else height):
                state[S_LAST_Y] = data
            else:
                counts[C_OUT_OF_RANGE] += 1
        elif code == 2 or code == 3:
            if data < (height if invert else width):
                ev[ne].t = _stamp(state)
                if invert:
                    ev[ne].x = state[S_LAST_Y]
                    ev[ne].y = data
                else:
                    ev[ne].x = data
                    ev[ne].y = state[S_LAST_Y]
                ev[ne].p = code & 1
                ne += 1
            else:
                counts[C_OUT_OF_RANGE] += 1
        elif code == 7:
            _wrap16(state, counts, data)
        elif code == 0:
            ni, nt = _davis_special(data, state, cur, imu, ni, trig, nt, counts)
        elif code == 5:
            _misc8(data, state, cur, params, counts)
        elif code == 4:
            counts[C_APS_SAMPLES] += 1
        else:   # code 6: misc-10 (APS exposure information)
            counts[C_APS_OTHER] += 1
    return ne, ni, nt, i


# --------------------------------------------------------------------------------------- DVXplorer
@numba.njit(cache=True, nogil=True)
def _dvx_run(words, start, ev, imu, trig, state, cur, params, counts):
    """Decode 16-bit DVXplorer words from ``start`` while room is left; returns (events, imu, triggers, next)."""
    ne = 0
    ni = 0
    nt = 0
    i = start
    n = words.shape[0]
    width = params[P_WIDTH]
    height = params[P_HEIGHT]
    invert = params[P_INVERT_XY]
    cols = height if invert else width    # the sensor's own column / row counts
    rows = width if invert else height
    while i < n and ne + 8 <= ev.shape[0] and ni < imu.shape[0] and nt < trig.shape[0]:
        w = np.int64(words[i])
        i += 1
        if w & 0x8000:
            state[S_CURRENT] = state[S_WRAP_ADD] + (w & 0x7FFF)
            continue
        code = (w >> 12) & 7
        data = w & 0xFFF
        if code == 2 or code == 3:
            base = state[S_G1] if code == 3 else state[S_G2]
            pol = 1 if (data & 0x100) == 0 else 0
            mask = data & 0xFF
            if mask:
                t = _stamp(state)
                x = state[S_LAST_X]
                for b in range(8):
                    if mask & (1 << b):
                        y = base + b
                        ev[ne].t = t
                        if invert:
                            ev[ne].x = y
                            ev[ne].y = x
                        else:
                            ev[ne].x = x
                            ev[ne].y = y
                        ev[ne].p = pol
                        ne += 1
        elif code == 1:
            col = data & 0x3FF
            if data & 0x800:
                nt = _trigger(trig, nt, _stamp(state), K_READOUT_START)
            if col < cols:
                state[S_LAST_X] = col
            else:
                counts[C_OUT_OF_RANGE] += 1
        elif code == 4:
            g1 = data & 0x3F
            off = (data >> 6) & 0x1F
            g2 = g1 - off if data & 0x800 else g1 + off
            if 8 * g1 < rows and 0 <= 8 * g2 < rows:
                state[S_G1] = 8 * g1
                state[S_G2] = 8 * g2
            else:
                counts[C_OUT_OF_RANGE] += 1
        elif code == 7:
            _wrap16(state, counts, data)
        elif code == 0:
            ni, nt, done = _common_special(data, state, cur, imu, ni, trig, nt, counts)
            if not done:
                counts[C_UNKNOWN] += 1
        elif code == 5:
            _misc8(data, state, cur, params, counts)
        else:
            counts[C_UNKNOWN] += 1
    return ne, ni, nt, i


# -------------------------------------------------------------------------------------- decoders
class UsbDecoder:
    """Stateful decoder of one camera's USB byte stream. Feed it the bulk transfers in order with
    ``decode(buf)``; a word cut by a transfer boundary is kept and completed by the next buffer.

    ``decode`` returns ``(events, imu, triggers)`` (``EVENT_DTYPE``, ``IMU_DTYPE``, ``TRIGGER_DTYPE``);
    ``counts`` holds what was dropped or met, by name (``COUNTERS``); ``pending_bytes`` is the size of an
    incomplete last word. Subclasses set ``word_bytes``, ``max_events_per_word`` and ``_kernel``.
    """
    word_bytes = 2
    max_events_per_word = 1
    model = "?"

    def __init__(self, width: int, height: int, invert_xy: bool = False, imu_flip: int = 0,
                 imu_kind: int = IMU_MPU6X50):
        self.width, self.height = int(width), int(height)
        self.state = np.zeros(STATE_LEN, np.int64)
        self.state[S_IMU_IGNORE] = 1        # until the first IMU start word
        self.params = np.zeros(PARAMS_LEN, np.int64)
        self.params[P_WIDTH], self.params[P_HEIGHT] = self.width, self.height
        self.params[P_INVERT_XY] = int(bool(invert_xy))
        self.params[P_IMU_FLIP] = int(imu_flip)
        self.params[P_IMU_KIND] = int(imu_kind)
        self._cur = np.zeros(7, np.float64)
        self._counts = np.zeros(len(COUNTERS), np.int64)
        self._pending = b""

    @property
    def counts(self) -> dict:
        return {k: int(v) for k, v in zip(COUNTERS, self._counts) if v}

    @property
    def pending_bytes(self) -> int:
        return len(self._pending)

    @property
    def last_time(self) -> int:
        """The latest output time (us)."""
        return int(self.state[S_LAST_OUT])

    def _words(self, buf):
        data = np.frombuffer(buf, np.uint8) if not isinstance(buf, np.ndarray) else buf.reshape(-1).view(np.uint8)
        if self._pending:
            data = np.concatenate([np.frombuffer(self._pending, np.uint8), data])
            self._pending = b""
        k = self.word_bytes
        usable = data.shape[0] // k * k
        if usable != data.shape[0]:
            self._pending = data[usable:].tobytes()
        return data[:usable].view("<u4" if k == 4 else "<u2")

    def decode(self, buf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        words = self._words(buf)
        n = words.shape[0]
        parts = ([], [], [])
        start = 0
        while True:   # one pass unless a corrupt stream is unusually dense in IMU ends or triggers
            left = n - start
            ev = np.empty(min(left * self.max_events_per_word, 1 << 21) + 8, EVENT_DTYPE)
            imu = np.empty(left // 9 + 8, IMU_DTYPE)
            trig = np.empty(left // 32 + 64, TRIGGER_DTYPE)
            ne, ni, nt, start = self._run(words, start, ev, imu, trig)
            for lst, a, k in zip(parts, (ev, imu, trig), (ne, ni, nt)):
                lst.append(a[:k])
            if start >= n:
                break
        if len(parts[0]) == 1:
            return parts[0][0], parts[1][0], parts[2][0]
        return tuple(np.concatenate(p) for p in parts)

    def _run(self, words, start, ev, imu, trig):
        raise NotImplementedError


class Dvs128Decoder(UsbDecoder):
    """DVS128 words (4 bytes); geometry fixed at 128 x 128."""
    word_bytes = 4
    model = "DVS128"

    def __init__(self, width: int = 128, height: int = 128, **_):
        super().__init__(128, 128)

    def _run(self, words, start, ev, imu, trig):
        ne, nt, nxt = _dvs128_run(words, start, ev, trig, self.state, self._counts)
        return ne, 0, nt, nxt


class DavisDecoder(UsbDecoder):
    """DAVIS words (FX2 and FX3 send the same stream)."""
    model = "DAVIS"

    def _run(self, words, start, ev, imu, trig):
        return _davis_run(words, start, ev, imu, trig, self.state, self._cur, self.params, self._counts)


class DvxplorerDecoder(UsbDecoder):
    """DVXplorer words (up to 8 events per group word); IMU is a Bosch BMI160."""
    max_events_per_word = 8
    model = "DVXplorer"

    def __init__(self, width: int = 320, height: int = 240, invert_xy: bool = False, imu_flip: int = 0,
                 imu_kind: int = IMU_BMI160):
        super().__init__(width, height, invert_xy, imu_flip, imu_kind)

    def _run(self, words, start, ev, imu, trig):
        return _dvx_run(words, start, ev, imu, trig, self.state, self._cur, self.params, self._counts)


# -------------------------------------------------------------------------------------- encoders
class _Words:
    """A growable uint16 / uint32 word buffer (the encoders run once per recording, not per event)."""

    def __init__(self, n, dtype):
        self.a = np.empty(max(int(n), 16), dtype)
        self.n = 0

    def room(self, k):
        if self.n + k > self.a.shape[0]:
            self.a = np.concatenate([self.a[:self.n], np.empty(max(self.a.shape[0], k), self.a.dtype)])

    def bytes(self):
        return self.a[:self.n].tobytes()


def _merged_times(events, imu, triggers):
    """Indices of the items of three time-sorted arrays in joint time order: (kind 0/1/2, index)."""
    t = np.concatenate([events["t"], imu["t"], triggers["t"]]).astype(np.int64)
    kind = np.concatenate([np.zeros(len(events), np.int8), np.ones(len(imu), np.int8),
                           np.full(len(triggers), 2, np.int8)])
    idx = np.concatenate([np.arange(len(events)), np.arange(len(imu)), np.arange(len(triggers))])
    order = np.argsort(t, kind="stable")
    return t[order], kind[order], idx[order]


MAX_DEVICE_TIME_US = 1 << 40   # 12.7 days: a device clock, not an epoch time


def _check_times(t, name):
    if len(t) and (t[0] < 0 or np.any(t[1:] < t[:-1])):
        raise ValueError(f"{name} encoder needs time-ordered items with t >= 0 (device time, us)")
    if len(t) and t[-1] >= MAX_DEVICE_TIME_US:
        raise ValueError(f"{name} encoder: time {int(t[-1])} us is not a device time (rebase the recording "
                         "to start near 0)")


@numba.njit(cache=True)
def _dvs128_encode(t, kind, idx, ex, ey, ep, out):
    k = 0
    out[k] = np.uint32(0x4000 << 16)       # timestamp reset first, as the camera does at start
    k += 1
    period = np.int64(0)
    for j in range(t.shape[0]):
        tj = t[j]
        target = tj >> 14
        while period < target:              # one wrap word per 2**14 us (big wraps included)
            out[k] = np.uint32(0x8000 << 16)
            k += 1
            period += 1
        ts = tj & 0x3FFF
        if kind[j] == 0:
            e = idx[j]
            addr = ((127 - np.int64(ey[e])) << 8) | ((127 - np.int64(ex[e])) << 1) | (0 if ep[e] else 1)
        else:
            addr = 0x8000
        out[k] = np.uint32((ts << 16) | addr)
        k += 1
    return k


def encode_dvs128(events: np.ndarray, triggers: np.ndarray | None = None) -> bytes:
    """The DVS128 word stream for time-ordered events (device times, us, >= 0; x, y < 128) and optional
    external sync triggers (any kind: the DVS128 has one sync input)."""
    ev = np.ascontiguousarray(events, EVENT_DTYPE)
    tr = np.empty(0, TRIGGER_DTYPE) if triggers is None else np.asarray(triggers, TRIGGER_DTYPE)
    if len(ev) and (int(ev["x"].max()) > 127 or int(ev["y"].max()) > 127):
        raise ValueError("DVS128 events need x, y < 128")
    t, kind, idx = _merged_times(ev, np.empty(0, IMU_DTYPE), tr)
    _check_times(t, "DVS128")
    n_wraps = int(t[-1] >> 14) if len(t) else 0
    out = np.empty(len(t) + n_wraps + 1, np.uint32)
    k = _dvs128_encode(t, kind, idx, ev["x"], ev["y"], ev["p"], out)
    return out[:k].tobytes()


@numba.njit(cache=True, inline="always")
def _advance16(tj, clock, out, k, max_mult):
    """Wrap and timestamp words that bring the device clock (period, low, valid) to ``tj``."""
    target = tj >> 15
    low = tj & 0x7FFF
    moved = False
    while clock[0] < target:
        m = min(target - clock[0], max_mult)
        out[k] = np.uint16(0x7000 | m)
        k += 1
        clock[0] += m
        clock[1] = 0
        moved = True
    if clock[1] != low or (moved and low != 0) or clock[2] == 0:
        out[k] = np.uint16(0x8000 | low)
        k += 1
        clock[1] = low
        clock[2] = 1
    return k


@numba.njit(cache=True, inline="always")
def _imu_words(out, k, raw, order, cfg):
    out[k] = np.uint16(5)                   # IMU start
    out[k + 1] = np.uint16(0x5000 | 0x300 | cfg)
    k += 2
    for a in range(7):
        v = raw[order[a]]
        out[k] = np.uint16(0x5000 | ((v >> 8) & 0xFF))
        out[k + 1] = np.uint16(0x5000 | (v & 0xFF))
        k += 2
    out[k] = np.uint16(7)                   # IMU end: the sample's time
    return k + 1


@numba.njit(cache=True)
def _davis_encode(t, kind, idx, ex, ey, ep, imu_raw, imu_order, imu_cfg, trig_code, out, max_mult, dvx):
    k = 0
    out[k] = np.uint16(1)                   # timestamp reset first
    k += 1
    clock = np.zeros(3, np.int64)           # period, low 15 bits, have a timestamp word
    last_a = np.int64(-1)                   # DAVIS: last row; DVXplorer: last column
    last_g = np.int64(-1)
    open_k = np.int64(-1)                   # DVXplorer: index of the group word events may still join
    open_bit = np.int64(-1)
    open_pol = np.int64(-1)
    for j in range(t.shape[0]):
        tj = t[j]
        before = k
        k = _advance16(tj, clock, out, k, max_mult)
        if k != before:
            open_k = -1
        kj = kind[j]
        if kj == 0:
            e = idx[j]
            x = np.int64(ex[e])
            y = np.int64(ey[e])
            p = np.int64(1 if ep[e] else 0)
            if not dvx:
                if y != last_a:
                    out[k] = np.uint16(0x1000 | y)
                    k += 1
                    last_a = y
                out[k] = np.uint16(((2 | p) << 12) | x)
                k += 1
                continue
            g = y >> 3
            bit = y & 7
            if x != last_a:
                out[k] = np.uint16(0x1000 | x)
                k += 1
                last_a = x
                open_k = -1
            if g != last_g:
                out[k] = np.uint16(0x4000 | g)     # group 1 = group 2 = g (offset 0)
                k += 1
                last_g = g
                open_k = -1
            if open_k >= 0 and open_k == k - 1 and open_pol == p and bit > open_bit:
                out[open_k] = np.uint16(out[open_k] | (1 << bit))
            else:
                out[k] = np.uint16(0x3000 | (0 if p else 0x100) | (1 << bit))
                open_k = k
                k += 1
            open_bit = bit
            open_pol = p
        elif kj == 1:
            k = _imu_words(out, k, imu_raw[idx[j]], imu_order, imu_cfg)
            open_k = -1
        else:
            out[k] = np.uint16(trig_code[idx[j]])
            k += 1
            open_k = -1
    return k


def _imu_raw(imu, bmi160, accel_fs, gyro_fs):
    """int64 raw samples (ax ay az temp gx gy gz) of IMU_DTYPE rows, saturated to int16; NaN -> 0."""
    a_lsb = 65536.0 / (4.0 * (1 << accel_fs))
    g_lsb = 65536.0 / (250.0 * (1 << (4 - gyro_fs))) if bmi160 else 65536.0 / (500.0 * (1 << gyro_fs))
    raw = np.zeros((len(imu), 7), np.int64)
    cols = [("ax", a_lsb, 0.0), ("ay", a_lsb, 0.0), ("az", a_lsb, 0.0),
            ("temp", 512.0 if bmi160 else 340.0, 23.0 if bmi160 else 35.0),
            ("gx", g_lsb, 0.0), ("gy", g_lsb, 0.0), ("gz", g_lsb, 0.0)]
    for c, (f, scale, off) in enumerate(cols):
        v = np.nan_to_num((imu[f].astype(np.float64) - off) * scale, nan=0.0)
        raw[:, c] = np.clip(np.rint(v), -32768, 32767).astype(np.int64) & 0xFFFF
    return raw


def _encode16(events, imu, triggers, width, height, max_wrap_multiplier, dvx, accel_fs, gyro_fs):
    name = "DVXplorer" if dvx else "DAVIS"
    ev = np.ascontiguousarray(events, EVENT_DTYPE)
    im = np.empty(0, IMU_DTYPE) if imu is None else np.asarray(imu, IMU_DTYPE)
    tr = np.empty(0, TRIGGER_DTYPE) if triggers is None else np.asarray(triggers, TRIGGER_DTYPE)
    if len(ev) and (int(ev["x"].max()) >= width or int(ev["y"].max()) >= height):
        raise ValueError(f"{name} events must lie inside {width} x {height}")
    if not 1 <= max_wrap_multiplier <= MAX_WRAP_MULTIPLIER:
        raise ValueError(f"max_wrap_multiplier must be in 1..{MAX_WRAP_MULTIPLIER}")
    codes = np.array([_SPECIAL_OF_KIND.get(int(k), -1) for k in tr["kind"]], np.int64)
    if np.any(codes < 0):   # a timestamp reset restarts the clock: encode the segments separately
        raise ValueError(f"{name} cannot send trigger kinds {sorted(set(tr['kind'][codes < 0].tolist()))} "
                         f"(encodable: {sorted(_SPECIAL_OF_KIND)})")
    t, kind, idx = _merged_times(ev, im, tr)
    _check_times(t, name)
    cfg = ((7 << 5) | (accel_fs << 3) | gyro_fs) if dvx else ((7 << 5) | (accel_fs << 2) | gyro_fs)
    order = np.array([1, 0, 2, 3, 5, 4, 6] if dvx else [0, 1, 2, 3, 4, 5, 6], np.int64)
    raw = _imu_raw(im, dvx, accel_fs, gyro_fs)
    n_wrap = int(t[-1] >> 15) // max_wrap_multiplier + 2 if len(t) else 0
    out = np.empty(4 * len(ev) + 17 * len(im) + len(tr) + 2 * len(t) + n_wrap + 8, np.uint16)
    k = _davis_encode(t, kind, idx, ev["x"], ev["y"], ev["p"], raw, order, cfg, codes, out,
                      int(max_wrap_multiplier), bool(dvx))
    return out[:k].tobytes()


def encode_davis(events, imu=None, triggers=None, width: int = 346, height: int = 260,
                 max_wrap_multiplier: int = MAX_WRAP_MULTIPLIER, accel_fs: int = 2, gyro_fs: int = 2) -> bytes:
    """The DAVIS word stream for time-ordered events, IMU samples (``accel_fs`` / ``gyro_fs``: the MPU's
    full-scale codes, default 8 g and 1000 deg/s) and triggers (kinds 1-4, 12, 13). ``max_wrap_multiplier``
    caps the multiplier of one wrap word (1 gives one word per 32.768 ms of silence, a wrap storm)."""
    return _encode16(events, imu, triggers, width, height, max_wrap_multiplier, False, accel_fs, gyro_fs)


def encode_dvxplorer(events, imu=None, triggers=None, width: int = 320, height: int = 240,
                     max_wrap_multiplier: int = MAX_WRAP_MULTIPLIER, accel_fs: int = 2, gyro_fs: int = 1) -> bytes:
    """The DVXplorer word stream (see ``encode_davis``); consecutive events of one timestamp, column,
    8-row group and polarity with rising rows share one group word, so order is kept. BMI160 full-scale
    codes: accel 2 (8 g), gyro 1 (1000 deg/s)."""
    return _encode16(events, imu, triggers, width, height, max_wrap_multiplier, True, accel_fs, gyro_fs)


def imu_resolution(model: str, accel_fs: int = 2, gyro_fs: int | None = None) -> tuple[float, float, float]:
    """One LSB of (accel in g, gyro in deg/s, temperature in C) for the encoders' default scales."""
    if model == "DVXplorer":
        gyro_fs = 1 if gyro_fs is None else gyro_fs
        return (4.0 * (1 << accel_fs)) / 65536.0, (250.0 * (1 << (4 - gyro_fs))) / 65536.0, 1 / 512.0
    gyro_fs = 2 if gyro_fs is None else gyro_fs
    return (4.0 * (1 << accel_fs)) / 65536.0, (500.0 * (1 << gyro_fs)) / 65536.0, 1 / 340.0


@numba.njit(cache=True)
def _word_clock(words, wide):
    """The stream time (decoder output time) at every word: what a device emulator paces by."""
    n = words.shape[0]
    out = np.empty(n, np.int64)
    state = np.zeros(STATE_LEN, np.int64)
    counts = np.zeros(len(COUNTERS), np.int64)
    for i in range(n):
        w = np.int64(words[i])
        if wide:
            ts = (w >> 16) & 0xFFFF
            if ts & 0x8000:
                if state[S_WRAP_ADD] == BIG_WRAP - DVS128_WRAP:
                    state[S_WRAP_ADD] = 0
                    state[S_OVERFLOW] += 1
                else:
                    state[S_WRAP_ADD] += DVS128_WRAP
                state[S_CURRENT] = state[S_WRAP_ADD]
            elif ts & 0x4000:
                _reset_clock(state, counts)
            else:
                state[S_CURRENT] = state[S_WRAP_ADD] + ts
        elif w & 0x8000:
            state[S_CURRENT] = state[S_WRAP_ADD] + (w & 0x7FFF)
        elif (w >> 12) == 7:
            _wrap16(state, counts, w & 0xFFF)
        elif w == 1:
            _reset_clock(state, counts)
        out[i] = _stamp(state)
    return out


def word_clock(buf, family: str) -> np.ndarray:
    """int64 stream time (us) of every word of a camera's byte stream (``family``: DVS128, DAVIS, DVXplorer)."""
    words = np.frombuffer(buf, "<u4" if family == "DVS128" else "<u2")
    return _word_clock(words, family == "DVS128")


def event_words(buf, family: str) -> np.ndarray:
    """Events carried by every word (0 for time, address and other words): what a device drops first."""
    if family == "DVS128":
        w = np.frombuffer(buf, "<u4")
        return (((w >> 30) == 0) & ((w & 0x8000) == 0)).astype(np.uint8)
    w = np.frombuffer(buf, "<u2")
    data = ((w & 0x8000) == 0) & (((w >> 12) & 7) >= 2) & (((w >> 12) & 7) <= 3)
    if family == "DAVIS":
        return data.astype(np.uint8)
    bits = np.unpackbits((w & 0xFF).astype(np.uint8)[:, None], axis=1).sum(axis=1, dtype=np.uint8)
    return np.where(data, bits, 0).astype(np.uint8)


DECODERS = {"DVS128": Dvs128Decoder, "DAVIS": DavisDecoder, "DVXplorer": DvxplorerDecoder}

__all__ = ["Dvs128Decoder", "DavisDecoder", "DvxplorerDecoder", "UsbDecoder", "encode_dvs128", "encode_davis",
           "encode_dvxplorer", "COUNTERS", "DECODERS", "imu_resolution", "word_clock",
           "event_words"]
