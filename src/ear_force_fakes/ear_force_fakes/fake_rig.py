"""A bench without hardware: the fake C-867 (TCP) and the fake FS1500NS (pty), coupled by a membrane.

Usage::

    python -m ear_force_fakes.fake_rig [--tcp-port 0] [--link /tmp/fs1500ns] [--noise-n 0.0005]

The fake controller (:mod:`ear_force_fakes.fake_c867`, with its M-663 stage model)
serves GCS on localhost TCP; the fake sensor (:mod:`ear_force_fakes.fake_sensor`)
streams frames at 1 kHz on a pty. The sensor's true force is the simulated
membrane's static contact law at the fake stage's position,
f = K (x - x_c)^n for x > x_c (K, n, x_c from ``config/membrane_sim.yaml``), so
the hardware graph profile closes a force loop through both drivers exactly as
on the bench, only against fakes. The fake stage follows eq. (48) with the
plant file's gain, damping and stiffness (no friction, delay or disturbance). The first stdout line is
``fake rig ready: tcp 127.0.0.1:<port>, sensor <path>``; it runs until SIGINT or
SIGTERM and then prints what each fake received and sent on stderr, and the
controller's last SMO value (``last SMO: 0`` means the stage was left at 0 V).

Faults for the fault-injection tests: SIGUSR1 stalls the sensor (no more
frames, as a hung microcontroller), SIGUSR2 is a C-867 losing power (the
drive stops and the TCP server closes). Each prints ``fault: ...`` with its
monotonic time on stdout. A cut cable instead (the link gone, the drive still
on) would leave the stage driven by the last SMO value: the hazard of
``gcs.mode: smo`` that docs/usm_driver.md and docs/hardware.md describe.

A test and demonstration tool: the membrane has no damping and the stage no
friction, so its numbers say nothing about the real device.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from collections.abc import Callable


def membrane_force(fake: object, stiffness: float, exponent: float, contact_mm: float) -> Callable[[float], float]:
    """The sensor's true force [N] as a function of time: the contact law at the fake stage's position now."""

    def force(_t: float) -> float:
        with fake.lock:                                               # type: ignore[attr-defined]
            fake.stage.advance(fake.smo, fake.servo, fake.target_mm)  # type: ignore[attr-defined]
            depth = fake.stage.x_mm - contact_mm                      # type: ignore[attr-defined]
        return stiffness * depth ** exponent if depth > 0.0 else 0.0

    return force


def main(argv: list[str] | None = None) -> int:
    """Run both fakes until SIGINT/SIGTERM."""
    ap = argparse.ArgumentParser(prog='fake_rig', description=__doc__.split('\n')[0])
    ap.add_argument('--tcp-port', type=int, default=0, help='GCS on 127.0.0.1:PORT (0: a free port)')
    ap.add_argument('--link', help='also make this symlink to the sensor pty')
    ap.add_argument('--noise-n', type=float, default=0.0005, help='sensor noise rms [N]')
    args = ap.parse_args(argv)

    from ear_force_fakes.fake_c867 import FakeC867, StageModel, TcpTransport
    from ear_force_fakes.fake_sensor import FakeSerialSensor
    from membrane_sim.plant import PlantParams

    plant = PlantParams.from_file()
    # The stage as eq. (48) identified it, stiffness included (the fake's default is a bare stage).
    fake = FakeC867(stage=StageModel(gain_mm_s2_per_v=plant.stage_gain, damping_per_s=plant.stage_damping,
                                     stiffness_per_s2=plant.stage_stiffness))
    tcp = TcpTransport(fake, args.tcp_port)
    sensor = FakeSerialSensor(force_n=membrane_force(fake, plant.membrane_stiffness, plant.membrane_exponent,
                                                     plant.membrane_contact_position_mm), noise_n=args.noise_n)
    path = sensor.open_pty()
    if args.link:
        if os.path.islink(args.link):
            os.unlink(args.link)
        os.symlink(path, args.link)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    faults: list[str] = []
    signal.signal(signal.SIGUSR1, lambda *_: faults.append('sensor stalled'))
    signal.signal(signal.SIGUSR2, lambda *_: faults.append('controller lost power'))
    tcp.start()
    sensor.start()
    print(f'fake rig ready: tcp {tcp.host}:{tcp.port}, sensor {args.link or path}', flush=True)
    try:
        while not stop.is_set():
            stop.wait(0.02)
            while faults:                      # acted on here, not in the signal handler
                fault = faults.pop(0)
                if fault == 'sensor stalled':
                    sensor.stall()
                else:
                    fake.power_off()                      # power lost: the drive stops with the link
                    tcp.close()
                print(f'fault: {fault} at {time.monotonic():.6f}', flush=True)
    finally:
        sensor.stop()
        tcp.close()
        if args.link and os.path.islink(args.link):
            os.unlink(args.link)
    print(f'fake rig stopped; C-867 commands: {fake.counts}; last SMO: {fake.smo}; sensor frames sent: '
          f'{sensor.sent}', file=sys.stderr, flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
