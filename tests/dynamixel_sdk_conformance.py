"""Conformance of `rig mock dynamixel --pty` with the MX-64(2.0) e-manual, checked from outside
with ROBOTIS's own host library (`dynamixel-sdk` from PyPI, PacketHandler(2.0)).

Run: python3 tests/dynamixel_sdk_conformance.py /dev/pts/N
against `rig mock dynamixel --pty --ids 1,2,3,4 --baud 57600 --overload 4`. Every row of the
issue is one `check`; the script prints one line per check and exits non-zero at the first
failure. (tests/dynamixel_sdk.rs starts the mock and runs this.)
"""

import os
import sys
import time

import dynamixel_sdk.port_handler as port_handler
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupBulkWrite,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

# The e-manual's addresses (MX-64(2.0) control table), re-declared here.
MODEL_NUMBER, ID, BAUD_RATE, RETURN_DELAY = 0, 7, 8, 9
OPERATING_MODE, SECONDARY_ID, PROTOCOL_TYPE = 11, 12, 13
CURRENT_LIMIT, VELOCITY_LIMIT, MAX_POSITION, SHUTDOWN = 38, 44, 48, 63
TORQUE, LED, STATUS_RETURN, REGISTERED, HW_ERROR = 64, 65, 68, 69, 70
GOAL_VELOCITY, PROFILE_ACCEL, PROFILE_VELOCITY = 104, 108, 112
REALTIME_TICK, MOVING, MOVING_STATUS, PRESENT_PWM = 120, 122, 123, 124
PRESENT_CURRENT, PRESENT_VELOCITY, VELOCITY_TRAJECTORY = 126, 128, 136
INDIRECT_ADDRESS_1, INDIRECT_ADDRESS_29 = 168, 578
BOOT_S = 0.3  # the mock is silent 200 ms after Reboot / Factory Reset

# The SDK's answer timeout is 2 × LATENCY_TIMER (the USB adapter's latency timer, 16 ms) plus
# the packet's wire time; RIG_SDK_LATENCY_MS raises it for a loaded host.
port_handler.LATENCY_TIMER = int(os.environ.get("RIG_SDK_LATENCY_MS", port_handler.LATENCY_TIMER))

port = PortHandler(sys.argv[1])
ph = PacketHandler(2.0)
assert port.openPort(), "cannot open the port"
assert port.setBaudRate(57600), "cannot set 57600 baud"
checks = 0


def check(name, ok, detail=""):
    global checks
    checks += 1
    print(("ok   " if ok else "FAIL ") + name + (f" ({detail})" if detail else ""))
    if not ok:
        sys.exit(1)


def read(dxl_id, address, size):
    f = {1: ph.read1ByteTxRx, 2: ph.read2ByteTxRx, 4: ph.read4ByteTxRx}[size]
    return f(port, dxl_id, address)


def write(dxl_id, address, size, value):
    f = {1: ph.write1ByteTxRx, 2: ph.write2ByteTxRx, 4: ph.write4ByteTxRx}[size]
    return f(port, dxl_id, address, value & ((1 << (8 * size)) - 1))


def value_is(name, dxl_id, address, size, want):
    v, r, e = read(dxl_id, address, size)
    check(name, r == COMM_SUCCESS and v == want, f"read {v}, result {r}, error {e:#x}")


def error_is(name, result_error, want):
    r, e = result_error
    check(name, r == COMM_SUCCESS and (e & 0x7F) == want, f"result {r}, error {e:#x}")


def drain():
    time.sleep(0.05)
    port.ser.reset_input_buffer()


# Ping, broadcast ping, absent id.
model, r, e = ph.ping(port, 1)
check("ping 1 answers model 311", r == COMM_SUCCESS and model == 311 and e == 0)
found, r = ph.broadcastPing(port)
check("broadcast ping finds 1..4", r == COMM_SUCCESS and sorted(found) == [1, 2, 3, 4], found)
check("ping of an absent id times out", ph.ping(port, 9)[1] == COMM_RX_TIMEOUT)

# Factory defaults (servo 3 is untouched).
for name, address, size, want in [
    ("Baud Rate", BAUD_RATE, 1, 1),
    ("Return Delay Time", RETURN_DELAY, 1, 250),
    ("Status Return Level", STATUS_RETURN, 1, 2),
    ("Current Limit", CURRENT_LIMIT, 2, 1941),
    ("Protocol Type", PROTOCOL_TYPE, 1, 2),
    ("Secondary ID", SECONDARY_ID, 1, 255),
    ("Max Position Limit", MAX_POSITION, 4, 4095),
    ("Shutdown", SHUTDOWN, 1, 52),
    ("Indirect Address 1", INDIRECT_ADDRESS_1, 2, 224),
    ("Indirect Address 29", INDIRECT_ADDRESS_29, 2, 634),
    ("Velocity Limit", VELOCITY_LIMIT, 4, 435),
]:
    value_is(f"default {name} = {want}", 3, address, size, want)

# The items beyond the old 16 are there: written and read back, no Access error.
for name, address, size, value in [
    ("Return Delay Time", RETURN_DELAY, 1, 100),
    ("Status Return Level", STATUS_RETURN, 1, 2),
    ("Velocity I Gain", 76, 2, 1000),
    ("Velocity P Gain", 78, 2, 120),
    ("Position D Gain", 80, 2, 5),
    ("Position I Gain", 82, 2, 6),
    ("Position P Gain", 84, 2, 700),
    ("Feedforward 2nd Gain", 88, 2, 7),
    ("Feedforward 1st Gain", 90, 2, 8),
    ("Profile Acceleration", PROFILE_ACCEL, 4, 0),
    ("Profile Velocity", PROFILE_VELOCITY, 4, 200),
    ("Indirect Address 1", INDIRECT_ADDRESS_1, 2, LED),
    ("Indirect Address 29", INDIRECT_ADDRESS_29, 2, LED),
]:
    error_is(f"write {name}", write(3, address, size, value), 0)
    value_is(f"read back {name}", 3, address, size, value)
error_is("write Return Delay Time back to 250", write(3, RETURN_DELAY, 1, 250), 0)
error_is("write Indirect Data 1 (-> LED)", write(3, 224, 1, 1), 0)
value_is("LED set through Indirect Data 1", 3, LED, 1, 1)
value_is("Indirect Data 29 reads LED", 3, 634, 1, 1)

# Data Range (0x04) for values outside an item's range; nothing stored.
error_is("Operating Mode 2 is a Data Range error", write(3, OPERATING_MODE, 1, 2), 0x04)
error_is("Velocity Limit 5000 is a Data Range error", write(3, VELOCITY_LIMIT, 4, 5000), 0x04)
value_is("Operating Mode still 3", 3, OPERATING_MODE, 1, 3)
value_is("Velocity Limit still 435", 3, VELOCITY_LIMIT, 4, 435)

# The common error codes.
error_is("Access error writing Present Current", write(1, PRESENT_CURRENT, 2, 0), 0x07)
error_is("Data Length error writing half of Goal Velocity",
         ph.writeTxRx(port, 1, GOAL_VELOCITY, 2, [1, 0]), 0x05)
error_is("Data Limit error for Goal Velocity beyond Velocity Limit",
         write(1, GOAL_VELOCITY, 4, 1000), 0x06)
# A Ping of ID 1 with its CRC broken: the servo answers CRC error (0x03).
port.ser.reset_input_buffer()
port.writePort([0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4F])
port.setPacketTimeout(11)
rx, r = ph.rxPacket(port, False)
check("CRC error (0x03) for a damaged instruction", r == COMM_SUCCESS and rx[8] & 0x7F == 0x03,
      f"result {r}")

# An ID change takes effect at once.
error_is("write ID 5 to servo 2", write(2, ID, 1, 5), 0)
check("ping 5 answers", ph.ping(port, 5)[1] == COMM_SUCCESS)
check("ping 2 times out", ph.ping(port, 2)[1] == COMM_RX_TIMEOUT)
error_is("write ID 2 back", write(5, ID, 1, 2), 0)
check("ping 2 answers again", ph.ping(port, 2)[1] == COMM_SUCCESS)

# Status Return Level: 1 answers Ping and Read only, 0 Ping only.
error_is("Status Return Level 1", write(3, STATUS_RETURN, 1, 1), 0)
check("a Write gets no answer at level 1", write(3, LED, 1, 0)[0] == COMM_RX_TIMEOUT)
value_is("but is applied, and a Read is answered", 3, LED, 1, 0)
check("a Write at level 0 gets no answer", write(3, STATUS_RETURN, 1, 0)[0] == COMM_RX_TIMEOUT)
check("a Read at level 0 gets no answer", read(3, LED, 1)[1] == COMM_RX_TIMEOUT)
check("a Ping at level 0 is answered", ph.ping(port, 3)[1] == COMM_SUCCESS)
ph.write1ByteTxOnly(port, 3, STATUS_RETURN, 2)
time.sleep(0.05)
value_is("back at level 2", 3, STATUS_RETURN, 1, 2)

# Sync Read / Write, Fast Sync Read.
sw = GroupSyncWrite(port, ph, LED, 1)
for i in (1, 2):
    sw.addParam(i, [1])
check("Sync Write", sw.txPacket() == COMM_SUCCESS)
sr = GroupSyncRead(port, ph, LED, 1)
for i in (1, 2, 3):
    sr.addParam(i)
check("Sync Read", sr.txRxPacket() == COMM_SUCCESS)
check("Sync Read data", [sr.getData(i, LED, 1) for i in (1, 2, 3)] == [1, 1, 0])
fr = GroupSyncRead(port, ph, PRESENT_CURRENT, 6)
for i in (1, 2, 3, 4):
    fr.addParam(i)
r = fr.fastSyncRead()
check("Fast Sync Read of current + velocity from 4 servos", r == COMM_SUCCESS, f"result {r}")
check("Fast Sync Read has data for all", all(fr.isAvailable(i, PRESENT_CURRENT, 2) for i in (1, 2, 3, 4)))
# Each servo's part in its place: the IDs read back in one Fast Sync Read equal a Sync Read's.
fi = GroupSyncRead(port, ph, ID, 1)
si = GroupSyncRead(port, ph, ID, 1)
for i in (4, 2, 1, 3):
    fi.addParam(i)
    si.addParam(i)
r = fi.fastSyncRead()
check("Fast Sync Read of ID from 4 servos in any order", r == COMM_SUCCESS, f"result {r}")
fast_ids = [fi.getData(i, ID, 1) for i in (1, 2, 3, 4)]
check("Fast Sync Read data in each servo's place", fast_ids == [1, 2, 3, 4], fast_ids)
r = si.txRxPacket()
check("Sync Read of ID agrees with Fast Sync Read", r == COMM_SUCCESS
      and [si.getData(i, ID, 1) for i in (1, 2, 3, 4)] == fast_ids)

# Bulk Read and Bulk Write.
bw = GroupBulkWrite(port, ph)
bw.addParam(1, LED, 1, [0])
bw.addParam(2, PROFILE_VELOCITY, 4, [50, 0, 0, 0])
check("Bulk Write", bw.txPacket() == COMM_SUCCESS)
time.sleep(0.02)
value_is("Bulk Write reached servo 1", 1, LED, 1, 0)
value_is("Bulk Write reached servo 2", 2, PROFILE_VELOCITY, 4, 50)
br = GroupBulkRead(port, ph)
br.addParam(1, MODEL_NUMBER, 2)
br.addParam(2, PROFILE_VELOCITY, 4)
br.addParam(3, ID, 1)
r = br.txRxPacket()
check("Bulk Read is answered", r == COMM_SUCCESS, f"result {r}")
check("Bulk Read data", (br.getData(1, MODEL_NUMBER, 2), br.getData(2, PROFILE_VELOCITY, 4),
                         br.getData(3, ID, 1)) == (311, 50, 3))

# Reg Write / Action.
error_is("Reg Write LED", ph.regWriteTxRx(port, 1, LED, 1, [1]), 0)
value_is("Registered Instruction = 1", 1, REGISTERED, 1, 1)
value_is("LED not yet applied", 1, LED, 1, 0)
check("Action", ph.action(port, 1) == COMM_SUCCESS)
drain()  # the SDK does not wait for Action's status packet
value_is("LED applied by Action", 1, LED, 1, 1)
value_is("Registered Instruction back to 0", 1, REGISTERED, 1, 0)

# Status items while the servo turns (servo 1, velocity mode).
error_is("velocity mode", write(1, OPERATING_MODE, 1, 1), 0)
error_is("torque on", write(1, TORQUE, 1, 1), 0)
error_is("Goal Velocity 100", write(1, GOAL_VELOCITY, 4, 100), 0)
time.sleep(0.3)
t1, r1, _ = read(1, REALTIME_TICK, 2)
time.sleep(0.1)
t2, r2, _ = read(1, REALTIME_TICK, 2)
dt = (t2 - t1) % 32768
check("Realtime Tick counts ms", r1 == r2 == COMM_SUCCESS and 90 <= dt <= 400, f"{t1} -> {t2}")
value_is("Moving = 1", 1, MOVING, 1, 1)
v, r, _ = read(1, PRESENT_PWM, 2)
check("Present PWM follows the speed (~320 of 885)", r == COMM_SUCCESS and 300 <= v <= 330, v)
value_is("Velocity Trajectory = Goal Velocity", 1, VELOCITY_TRAJECTORY, 4, 100)
error_is("Profile Acceleration 10", write(1, PROFILE_ACCEL, 4, 10), 0)
error_is("Goal Velocity 300", write(1, GOAL_VELOCITY, 4, 300), 0)
time.sleep(0.1)
v, r, _ = read(1, MOVING_STATUS, 1)
check("Moving Status shows the profile ongoing (bit 1)", r == COMM_SUCCESS and v & 0x02, v)
v, r, _ = read(1, VELOCITY_TRAJECTORY, 4)
check("Velocity Trajectory ramps between 100 and 300", r == COMM_SUCCESS and 100 < v < 300, v)
error_is("torque off", write(1, TORQUE, 1, 0), 0)
time.sleep(0.5)
value_is("Moving = 0 once stopped", 1, MOVING, 1, 0)

# Clear (multi-turn), while stopped.
error_is("Clear multi-turn while stopped", ph.clearMultiTurn(port, 1), 0)
v, r, _ = read(1, 132, 4)
check("Present Position within one turn after Clear", r == COMM_SUCCESS and 0 <= v < 4096, v)

# Reboot clears a hardware error (servo 4 starts in overload) and restores RAM.
v, r, e = read(4, HW_ERROR, 1)
check("servo 4 reports overload with the alert bit", r == COMM_SUCCESS and v == 0x20 and e & 0x80,
      f"{v:#x} error {e:#x}")
error_is("torque on refused after a shutdown", write(4, TORQUE, 1, 1), 0x01)
error_is("LED on before Reboot", write(4, LED, 1, 1), 0)
r, e = ph.reboot(port, 4)
check("Reboot is acknowledged", r == COMM_SUCCESS, f"result {r}")
check("silent while booting", ph.ping(port, 4)[1] == COMM_RX_TIMEOUT)
time.sleep(BOOT_S)
value_is("Hardware Error Status cleared by Reboot", 4, HW_ERROR, 1, 0)
value_is("RAM back to defaults (LED 0)", 4, LED, 1, 0)
error_is("torque on works again", write(4, TORQUE, 1, 1), 0)
error_is("torque off", write(4, TORQUE, 1, 0), 0)

# Factory Reset: 0x02 keeps ID and baud rate, 0x01 keeps ID.
error_is("Return Delay Time 20 on servo 4", write(4, RETURN_DELAY, 1, 20), 0)
error_is("Factory Reset 0x02", ph.factoryReset(port, 4, 0x02), 0)
time.sleep(BOOT_S)
value_is("Return Delay Time back to 250", 4, RETURN_DELAY, 1, 250)
error_is("Secondary ID 9 on servo 4", write(4, SECONDARY_ID, 1, 9), 0)
error_is("Factory Reset 0x01", ph.factoryReset(port, 4, 0x01), 0)
time.sleep(BOOT_S)
value_is("ID kept by 0x01", 4, ID, 1, 4)
value_is("Secondary ID back to 255", 4, SECONDARY_ID, 1, 255)

# Timing: a 4-byte read at 57 600 baud with the default 500 us return delay needs >= 5.2 ms
# (14 + 15 bytes x 10 bits / 57 600 + 0.5 ms = 5.53 ms).
best = 1.0
for _ in range(5):
    t0 = time.perf_counter()
    v, r, _ = read(2, PRESENT_VELOCITY, 4)
    best = min(best, time.perf_counter() - t0)
    check("timed read answered", r == COMM_SUCCESS)
check("a 4-byte read at 57 600 baud takes >= 5.2 ms", 0.0052 <= best < 1.0, f"{best * 1e3:.2f} ms")

port.closePort()
print(f"{checks} checks passed")
