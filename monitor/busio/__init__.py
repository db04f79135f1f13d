"""The bus edge: CAN frames in, canonical SI
signals out, and the monitor's own frames back onto the bus.

- ``signals``: canonical names, SignalStatus, SignalValue, SignalSnapshot
- ``config``: the bus / database / mapping config sections
- ``database``: loading databases cantools reads, E2E attributes
- ``mapping``: the mapping checked against the databases (ResolvedMapping)
- ``units``: database units -> SI
- ``bitcodec``: precompiled shift/mask signal extraction
- ``crc``: CRC8 SAE J1850 and E2E Profile 1
- ``supervision``: frame classification and per-message debouncing
- ``decoder``: SignalDecoder (feed frames, snapshot per cycle, counters)
- ``derived``: canonical signals computed from mapped ones
- ``encoder``: FrameEncoder (any message, counter + CRC filled in)
- ``outputs``: MonitorCommand / diagnostics encoders and the OutputSender
"""
