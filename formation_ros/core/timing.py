"""Sampling instants as integer nanoseconds, so that every node computes the same times."""

NS_PER_S = 1_000_000_000


def seconds(stamp_ns: int) -> float:
    """A stamp in integer nanoseconds as seconds."""
    return stamp_ns / NS_PER_S


def period_ns(dt: float) -> int:
    """A control period [s] as integer nanoseconds (rejects periods below 1 µs)."""
    ns = round(dt * NS_PER_S)
    if ns < 1000:
        raise ValueError(f'dt: must be >= 1e-6 s, got {dt}')
    return ns
