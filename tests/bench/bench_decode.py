"""Decode benchmark: frames/s through SignalDecoder.feed (decode + E2E CRC +
counter supervision + range/qualifier checks + SI conversion) against cantools
``Database.decode_message`` alone (decode_choices=False) on the same frames,
measured in the same run. Also the per-cycle snapshot cost.

Run: .venv/bin/python tests/bench/bench_decode.py [--frames N]
"""

from __future__ import annotations

import argparse
import math
import time

from monitor.busio.decoder import SignalDecoder
from monitor.busio.encoder import FrameEncoder
from monitor.config.loader import default_config_path, load_config_and_mapping

#: message name -> period [s] and a physical value set (a steady 60 km/h left turn)
TRAFFIC = {
    "WheelSpeeds": (0.01, {"WheelSpeed_FL": 59.0, "WheelSpeed_FR": 61.0, "WheelSpeed_RL": 59.5, "WheelSpeed_RR": 60.5}),
    "YawRateAccel": (0.01, {"YawRate": 12.0, "LongitudinalAccel": 0.1, "LateralAccel": 3.5}),
    "SteeringAngle": (0.01, {"SteeringWheelAngle": 45.0, "SteeringWheelRate": 1.0}),
    "InsMotion": (0.01, {"SideslipAngle": -0.8, "LateralVelocity": -0.2, "GroundSpeed": 60.0}),
    "ExcitationRequest": (0.02, {"ExcitationRequested": 1, "RequestedTorque": 400.0, "RequestedFrontBias": 0.5,
                                 "RequestedFrontTorque": 200.0, "RequestedRearTorque": -200.0}),
    "EngineStatus": (0.02, {"EngineGear": 4, "EngineTorque": 120.0, "EngineSpeed": 2100.0, "FrontAxleTorque": 1500.0}),
    "BrakePressures": (0.02, {"BrakePressure_FL": 0.0, "BrakePressure_FR": 0.0, "BrakePressure_RL": 12.0, "BrakePressure_RR": 12.0}),
    "BrakePedal": (0.02, {"MasterCylinderPressure": 0.0}),
    "EscAbsStatus": (0.02, {}),
    "FrictionEstimate": (0.1, {"RoadFriction": 0.8, "RoadFrictionQuality": 0.9}),
}


def make_frames(encoder: FrameEncoder, seconds: float) -> list:
    frames = []
    for name, (period, values) in TRAFFIC.items():
        for k in range(int(seconds / period)):
            frames.append(encoder.encode(name, values, timestamp=k * period))
    frames.sort(key=lambda m: m.timestamp)
    return frames


def best_rate(fn, frames, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(frames)
        best = min(best, time.perf_counter() - t0)
    return len(frames) / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated bus time (default 10 s)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    cfg, mapping = load_config_and_mapping(default_config_path())
    encoder = FrameEncoder.from_config(cfg, mapping)
    frames = make_frames(encoder, args.seconds)
    db = mapping.database.databases[0]

    def cantools_only(fr):
        decode = db.decode_message
        for m in fr:
            decode(m.arbitration_id, m.data, decode_choices=False)

    def ours(fr):
        dec = SignalDecoder(mapping)
        feed = dec.feed
        for m in fr:
            feed(m)

    rate_ct = best_rate(cantools_only, frames, args.repeats)
    rate_ours = best_rate(ours, frames, args.repeats)

    dec = SignalDecoder(mapping)
    for m in frames:
        dec.feed(m)
    t_end = frames[-1].timestamp
    n_snap = 2000
    t0 = time.perf_counter()
    for _ in range(n_snap):
        dec.snapshot(t_end)
    snap_us = (time.perf_counter() - t0) / n_snap * 1e6
    counters = dec.counters()
    assert counters.accepted == len(frames), counters

    print(f"frames: {len(frames)} ({len(frames) / args.seconds:.0f} frames/s of bus traffic, {len(TRAFFIC)} messages)")
    print(f"cantools decode_message alone        : {rate_ct:10.0f} frames/s ({1e6 / rate_ct:6.2f} us/frame)")
    print(f"SignalDecoder.feed (decode+supervise): {rate_ours:10.0f} frames/s ({1e6 / rate_ours:6.2f} us/frame)")
    print(f"ratio feed / cantools                : {rate_ours / rate_ct:10.2f}x")
    print(f"snapshot of {len(dec.snapshot(t_end))} signals            : {snap_us:10.1f} us per cycle")


if __name__ == "__main__":
    main()
