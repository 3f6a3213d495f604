"""Reads the joint positions from a UR controller (or `p2pt ursim`) with the unmodified
third-party client of the PyPI package `ur-rtde` (SDU Robotics) and prints them as JSON.

    python3 scripts/ur_rtde_check.py [host]

Exit code 3 when ur_rtde is not installed (the test suite then skips with a message)."""
import json
import sys

try:
    import rtde_receive
except ImportError:
    print("ur_rtde is not installed (pip install ur-rtde)", file=sys.stderr)
    sys.exit(3)

host = sys.argv[1] if len(sys.argv) > 1 else "127.0.0.1"
receive = rtde_receive.RTDEReceiveInterface(host)
q = receive.getActualQ()
result = {
    "connected": receive.isConnected(),
    "actual_q": list(q),
    "robot_mode": receive.getRobotMode(),
    "safety_mode": receive.getSafetyMode(),
    "timestamp": receive.getTimestamp(),
}
receive.disconnect()
print(json.dumps(result))
