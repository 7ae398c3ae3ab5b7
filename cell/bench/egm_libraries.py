"""Why the EGM driver has its own messages and socket: the PyPI EGM libraries, measured.

``python -m cell.bench.egm_libraries [PYTHON]`` times one EGM cycle on loopback (the robot's
``EgmRobot`` received and decoded, an ``EgmSensor`` pose built, encoded and sent) for the
cell's driver code and, when ``PYTHON`` (default: this interpreter) has them installed,
``abb-robot-client`` (``abb_robot_client.egm.EGM``) and ``abbrobotegm``
(``ABBRobotEGM.egm.EGM``); it sends each a garbage datagram, and imports the two
libraries into one interpreter. Each implementation runs in its own process, since the
two libraries cannot share one (the last row). docs/drivers.md has the table.
"""

from __future__ import annotations

import json
import subprocess
import sys

_PROBE = r"""
import json, socket, sys, time
import numpy as np
which, n = sys.argv[1], 20000

def robot_bytes(pb):
    m = pb.EgmRobot()
    m.header.seqno, m.header.tm, m.header.mtype = 7, 1234, pb.EgmHeader.MSGTYPE_DATA
    for part in (m.feedBack, m.planned):
        part.joints.joints.extend([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
        c = part.cartesian
        c.pos.x, c.pos.y, c.pos.z = 1200.0, 10.0, 1500.0
        c.orient.u0, c.orient.u1, c.orient.u2, c.orient.u3 = 0.5, 0.5, 0.5, 0.5
    m.motorState.state = pb.EgmMotorState.MOTORS_ON
    m.mciState.state = pb.EgmMCIState.MCI_RUNNING
    return m.SerializeToString()

robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
robot.bind(("127.0.0.1", 0))
out = {"which": which}
if which == "cell":
    from devices.robot import egm_pb2 as pb
    from devices.robot.egm import decode_robot, encode_pose
    sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sensor.bind(("127.0.0.1", 0))
    T = np.eye(4)
    T[:3, 3] = [1.2, 0.01, 1.5]
    def cycle(data):
        robot.sendto(data, sensor.getsockname())
        decode_robot(sensor.recvfrom(65536)[0])
        sensor.sendto(encode_pose(7, T), robot.getsockname())
        robot.recvfrom(65536)
    def garbage():
        try:
            decode_robot(b"\xff\xff\xff")
        except ValueError:
            return "dropped (ValueError, counted)"
        return "accepted"
    out["binds"] = "the configured address"
else:
    if which == "abb-robot-client":
        from abb_robot_client import egm as lib
        from abb_robot_client._egm_protobuf import egm_pb2 as pb
    else:
        from ABBRobotEGM import egm as lib
        from ABBRobotEGM._egm_protobuf import egm_pb2 as pb
    client = lib.EGM(port=0)
    address = ("127.0.0.1", client.socket.getsockname()[1])
    def cycle(data):
        robot.sendto(data, address)
        assert client.receive_from_robot(timeout=1.0)[0]
        client.send_to_robot_cart(np.array([1200.0, 10.0, 1500.0]), np.array([1.0, 0, 0, 0]))
        robot.recvfrom(65536)
    def garbage():
        robot.sendto(b"\xff\xff\xff", address)
        try:
            client.receive_from_robot(timeout=1.0)
        except Exception as exc:
            return f"{type(exc).__name__} raised out of receive_from_robot"
        return "dropped"
    out["binds"] = "all interfaces" if client.socket.getsockname()[0] == "0.0.0.0" else "?"
data = robot_bytes(pb)
times = []
for _ in range(n):
    t = time.perf_counter()
    cycle(data)
    times.append(time.perf_counter() - t)
a = np.array(times) * 1e6
out.update(p50_us=float(np.median(a)), p99_us=float(np.percentile(a, 99)), garbage=garbage())
print(json.dumps(out))
"""

_BOTH = "import abb_robot_client.egm, ABBRobotEGM.egm"


def main(python: str = sys.executable) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title="One EGM cycle on loopback (decode EgmRobot, encode EgmSensor), 20000 cycles"
    )
    for column in ("implementation", "p50 µs", "p99 µs", "a garbage datagram", "listens on"):
        table.add_column(column)
    for which in ("cell", "abb-robot-client", "abbrobotegm"):
        interpreter = sys.executable if which == "cell" else python
        run = subprocess.run(
            [interpreter, "-c", _PROBE, which], capture_output=True, text=True, timeout=600
        )
        if run.returncode != 0:
            last = (run.stderr.strip().splitlines() or ["?"])[-1]
            table.add_row(which, "-", "-", f"not run: {last[:60]}", "-")
            continue
        r = json.loads(run.stdout.strip().splitlines()[-1])
        table.add_row(which, f"{r['p50_us']:.1f}", f"{r['p99_us']:.1f}", r["garbage"], r["binds"])
    Console().print(table)
    both = subprocess.run([python, "-c", _BOTH], capture_output=True, text=True, timeout=120)
    last = (both.stderr.strip().splitlines() or ["imported"])[-1]
    Console().print(f"both libraries in one interpreter: {last[:160]}")


if __name__ == "__main__":
    main(*sys.argv[1:2])
