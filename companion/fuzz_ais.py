"""`companion fuzz` target "nmea": datagrams into the daemon's real AIS NMEA path.

One case is one UDP datagram sent over 127.0.0.1 to the link ``open_ais_link`` opens (`AISUdpSource` +
`AISDecoder`), whose reports go into the daemon's `Tracker`; every 16th case the tracked targets also go
through the rc_override pipeline with a fixed own state. Checks (a failed check is a crash): no exception;
every tracked target finite; the thruster command finite and in [-1, 1].

Inputs: real sentences from the shipped sample (/work/shared/data/ais, or tests' copy) mutated in the
payload (checksum recomputed, so the decoder sees them) or not (bad checksum); broken multi-part messages
(parts dropped, repeated, reordered, sequence ids mixed); packed datagrams (up to 60 lines, mixed line
ends); tag blocks; sentences pyais encodes from wild field values (lat 91, lon 181, SOG 102.3, COG 360,
heading 511, turn -128 ...); random bytes. A case is *rejected* when it produced no target report.
"""

from __future__ import annotations

import functools
import random
import socket
from pathlib import Path

from companion.fuzz_mavlink import Wild, check_command, check_targets, mutate_bytes

SAMPLE_PATHS = (Path("/work/shared/data/ais/nmea_data_sample.txt"),
                Path(__file__).resolve().parent.parent / "tests" / "data" / "nmea_data_sample.txt")
ORIGIN = (37.286, 23.091, 0.0)  # the sample's median position
ARMOR = "0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVW`abcdefghijklmnopqrstuvw"
_BUILTIN = ("!AIVDM,1,1,,A,13RlIW?04F1beOVEFLB9bRvH0L0L,0*6C", "!AIVDM,1,1,,B,35VwAv0300QcEQ`EGcpN40jD0PUQ,0*61",
            "!AIVDM,1,1,,B,B39H9GP0;@H136UI3ijEowU5oP06,0*14")


@functools.cache
def sample_sentences() -> tuple[str, ...]:
    """The real sentences (the shipped sample when present, else three built in)."""
    for p in SAMPLE_PATHS:
        if p.is_file():
            lines = tuple(ln.strip() for ln in p.read_text(errors="replace").splitlines() if ln.startswith("!"))
            if lines:
                return lines
    return _BUILTIN


def checksum(body: str) -> str:
    """NMEA checksum of the text between '!' and '*'."""
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"{c & 0xFF:02X}"


def with_checksum(sentence: str) -> str:
    body = sentence[1:].split("*", 1)[0]
    return f"!{body}*{checksum(body)}"


def mutate_payload(sentence: str, rng: random.Random) -> str:
    """Mutate the fields (payload characters, fill bits, counts, channel) of one sentence."""
    head, _, _ = sentence.partition("*")
    f = head.split(",")
    if len(f) < 7:
        return sentence
    op = rng.randrange(6)
    if op == 0 and f[5]:  # payload characters
        p = list(f[5])
        for _ in range(rng.randint(1, 4)):
            p[rng.randrange(len(p))] = rng.choice(ARMOR + "xyz!*,~ ")
        f[5] = "".join(p)
    elif op == 1:  # payload length
        f[5] = f[5][: rng.randrange(len(f[5]) + 1)] if rng.random() < 0.5 else f[5] + "".join(
            rng.choice(ARMOR) for _ in range(rng.randrange(1, 80)))
    elif op == 2:  # fill bits
        f[6] = rng.choice(("0", "5", "6", "9", "", "x", "-1"))
    elif op == 3:  # fragment count / number / sequence id
        i = rng.choice((1, 2, 3))
        f[i] = rng.choice(("0", "1", "2", "9", "", "x", "99999"))
    elif op == 4:  # channel / talker
        f[4] = rng.choice(("A", "B", "1", "2", "", "ZZ"))
        f[0] = rng.choice(("!AIVDM", "!AIVDO", "!BSVDM", "!ABVDM", "$AIVDM", "!AIXXX"))
    else:  # a type byte that is rarely sent: 4, 9, 14, 21, 24, 27 ...
        if f[5]:
            f[5] = rng.choice("49>EHK") + f[5][1:]
    return with_checksum(",".join(f))


def wild_sentences(wild: Wild) -> list[str]:
    """Sentences pyais encodes from wild field values (position, static, class B, long range, aid to nav)."""
    from pyais.encode import encode_dict

    rng = wild.rng
    t = rng.choice((1, 2, 3, 5, 18, 19, 21, 24, 27))
    d = {"type": t, "mmsi": rng.choice((rng.randrange(1, 999_999_999), wild.int() % 2**30))}
    for k, span in (("lat", 91.0), ("lon", 181.0)):
        d[k] = rng.choice((rng.uniform(-span, span), ORIGIN[0 if k == "lat" else 1] + rng.uniform(-0.05, 0.05),
                           91.0 if k == "lat" else 181.0))
    for k, hi in (("speed", 102.3), ("course", 360.0), ("heading", 511), ("turn", 127), ("status", 15),
                  ("shipname", None), ("partno", 1), ("to_bow", 511), ("to_stern", 511), ("accuracy", 1)):
        if hi is None:
            d[k] = "".join(rng.choice("ABCXYZ @") for _ in range(rng.randrange(21)))
        else:
            d[k] = rng.choice((hi, 0, rng.uniform(0, hi) if isinstance(hi, float) else rng.randrange(int(hi) + 1)))
    try:
        return encode_dict(d, talker_id="AI", radio_channel=rng.choice("AB"), seq_id=rng.randrange(10))
    except Exception:  # noqa: BLE001 - pyais refuses some wild values: not an input we can send
        return [rng.choice(sample_sentences())]


def multipart(rng: random.Random, wild: Wild) -> list[str]:
    """A broken (or whole) multi-part message: a 2-part type 5 with parts dropped / repeated / reordered."""
    from pyais.encode import encode_dict

    parts = encode_dict({"type": 5, "mmsi": rng.randrange(1, 999_999_999), "shipname": "FUZZ", "callsign": "FZ1",
                         "to_bow": 20, "to_stern": 5, "to_port": 3, "to_starboard": 3, "destination": "X" * 20},
                        talker_id="AI", radio_channel="A", seq_id=rng.randrange(10))
    op = rng.randrange(5)
    if op == 0:
        parts = parts[1:]
    elif op == 1:
        parts = parts[::-1]
    elif op == 2:
        parts = [parts[0], parts[0], *parts[1:]]
    elif op == 3:
        parts = [parts[0], rng.choice(sample_sentences()), *parts[1:]]
    return parts


class NmeaTarget:
    name = "nmea"

    def __init__(self) -> None:
        from companion.config import load_boat, load_method
        from companion.core.guidance import Route
        from companion.core.pipeline import Pipeline
        from companion.core.tracker import Tracker
        from companion.core.types import OwnState
        from companion.links.ais import AISConfig, open_ais_link
        from companion.links.mavlink_out import OutputConfig, RcOverrideOutput

        self.link = open_ais_link(AISConfig(udp_host="127.0.0.1", udp_port=0), ORIGIN)
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.tx.connect(("127.0.0.1", self.link.source.port))
        method = load_method("default")
        self.tracker = Tracker(method.tracker)
        self.pipeline = Pipeline(method, load_boat("otter"), Route([[0.0, 0.0], [2000.0, 0.0]]), "tvo")
        self.own = OwnState
        self.out_cfg = OutputConfig.from_table({"mode": "rc_override"})
        self.pwm = RcOverrideOutput(None, self.out_cfg).pwm
        self.t_us = 1_000_000
        self.n = 0

    def close(self) -> None:
        self.tx.close()
        self.link.close()

    def baseline(self) -> None:
        pass

    def make(self, wild: Wild) -> bytes:
        rng = wild.rng
        r = rng.random()
        real = rng.choice(sample_sentences())
        if r < 0.3:
            lines = [mutate_payload(real, rng)]
        elif r < 0.4:
            lines = [real[:-2] + rng.choice(("00", "ZZ", "", real[-1] + real[-2]))]  # bad checksum
        elif r < 0.6:
            lines = wild_sentences(wild)
        elif r < 0.7:
            lines = multipart(rng, wild)
        elif r < 0.85:  # packed datagram
            lines = [rng.choice(sample_sentences()) if rng.random() < 0.7 else mutate_payload(real, rng)
                     for _ in range(rng.randint(2, 60))]
        elif r < 0.92:  # tag block
            tag = f"s:fuzz{rng.randrange(99)},c:{rng.randrange(2**31)}"
            lines = [f"\\{tag}*{checksum(tag) if rng.random() < 0.7 else '00'}\\{real}"]
        else:
            return mutate_bytes(real.encode(), rng) if rng.random() < 0.5 else rng.randbytes(rng.randrange(200))
        sep = rng.choice(("\r\n", "\n", "\r\n", "\r"))
        return (sep.join(lines) + (sep if rng.random() < 0.8 else "")).encode("ascii", errors="replace")

    def run(self, data: bytes) -> bool:
        self.tx.send(data)
        self.t_us += 10_000
        reports = self.link.poll(self.t_us)
        for rep in reports:
            self.tracker.report(rep)
        self.tracker.drop_stale(self.t_us)
        ts = self.tracker.predict(self.t_us)
        check_targets(ts)
        self.n += 1
        if self.n % 16 == 0:
            own = self.own(t_us=self.t_us, x=0.0, y=0.0, vn=1.5, ve=0.0, psi=0.0, r=0.0, pos_t_us=self.t_us,
                           att_t_us=self.t_us)
            check_command(self.pipeline.step(own, ts), self.pwm, self.out_cfg)
        return bool(reports)
