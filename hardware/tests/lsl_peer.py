"""pylsl peer for hardware/tests/lsl.rs (liblsl 1.18 from the pylsl wheel).

Run only inside the private network namespace the Rust test creates.

  lsl_peer.py outlet NAME SOURCE_ID SAMPLES   publish a 3-channel float32 EEG stream at 125 Hz:
                                              sample k = [k, k + 0.5, -k], pushed in chunks of 5
                                              in real time, then linger 2 s and exit.
  lsl_peer.py inlet LABELS CUES ROBOT SECS    resolve the three named streams, read them for SECS
                                              seconds and print one JSON object with what arrived.
"""
import json
import sys
import time

import pylsl


def outlet(name, source_id, samples):
    info = pylsl.StreamInfo(name, "EEG", 3, 125.0, "float32", source_id)
    chans = info.desc().append_child("channels")
    for label in ("C3", "Cz", "C4"):
        ch = chans.append_child("channel")
        ch.append_child_value("label", label)
        ch.append_child_value("unit", "microvolts")
    out = pylsl.StreamOutlet(info, chunk_size=5)
    # Wait for the Rust inlet so no sample is pushed before anyone listens.
    if not out.wait_for_consumers(15.0):
        print("no consumer", file=sys.stderr)
        sys.exit(2)
    start = pylsl.local_clock()
    k = 0
    while k < samples:
        chunk = [[float(i), i + 0.5, -float(i)] for i in range(k, min(k + 5, samples))]
        k += len(chunk)
        out.push_chunk(chunk)
        # Real time: the chunk's last sample is due at start + (k - 1) / 125.
        delay = start + k / 125.0 - pylsl.local_clock()
        if delay > 0:
            time.sleep(delay)
    time.sleep(2.0)


def inlet(labels, cues, robot, secs):
    found = {}
    deadline = time.time() + 15.0
    while len(found) < 3 and time.time() < deadline:
        for info in pylsl.resolve_streams(wait_time=1.0):
            if info.name() in (labels, cues, robot):
                found[info.name()] = info
    if len(found) < 3:
        print(json.dumps({"error": "not found", "found": sorted(found)}))
        sys.exit(3)
    inlets = {name: pylsl.StreamInlet(info) for name, info in found.items()}
    for i in inlets.values():
        i.open_stream(timeout=10.0)
    got = {name: [] for name in inlets}
    channels = {}
    for name, i in inlets.items():
        desc = i.info(timeout=5.0)
        ch = desc.desc().child("channels").child("channel")
        labels_ = []
        while not ch.empty():
            labels_.append([ch.child_value("label"), ch.child_value("unit")])
            ch = ch.next_sibling()
        channels[name] = {"type": desc.type(), "format": desc.channel_format(), "labels": labels_}
    # Tell the Rust side we are ready by connecting (it waits for consumers), then read.
    end = time.time() + secs
    while time.time() < end:
        for name, i in inlets.items():
            sample, ts = i.pull_sample(timeout=0.01)
            if sample is not None:
                got[name].append({"value": sample, "t": ts + i.time_correction()})
    print(json.dumps({"streams": got, "channels": channels, "clock": pylsl.local_clock()}))


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "outlet":
        outlet(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    elif mode == "inlet":
        inlet(sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5]))
    else:
        sys.exit(f"unknown mode {mode}")
