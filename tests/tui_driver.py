"""The harness of the TUI tests (tests/test_tui*.py): the sample curves, tiny generators (their
mechanisms are random, which is all the app's bookkeeping needs), and `drive`, which runs a
scenario on a fresh app under Pilot (`App.run_test`) once its first run has finished."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads

import asyncio
import csv
import io
import threading
import time
from pathlib import Path

from tiny import tiny_model

import engine
from engine.model.generator import Generator
from engine.synthesis.pool import CSV_COLUMNS
from tui.app import SmoothSynthApp

ROOT = Path(__file__).resolve().parents[1]
CURVE = ROOT / "sample_curves" / "fourbar_crank_rocker.csv"
OPEN_CURVE = ROOT / "sample_curves" / "open_arc_mm.csv"
TIMEOUT = 120.0  # seconds a run may take on a busy machine



def tiny_generator(seed: int) -> Generator:
    return Generator(tiny_model(seed))


GEN = tiny_generator(0)
GEN_B = tiny_generator(1)


class SlowGen:
    """A generator that takes `delay` seconds longer (to cancel a run while it runs)."""

    def __init__(self, gen, delay: float) -> None:
        self.gen, self.delay = gen, delay

    def decode(self, *args, **kw):
        time.sleep(self.delay)
        return self.gen.decode(*args, **kw)


class HeldGen:
    """A generator whose decode, once `hold()` is called, waits until `release()` (a run that
    is still running when the test looks, however slow the machine)."""

    def __init__(self, gen) -> None:
        self.gen, self.open = gen, threading.Event()
        self.open.set()

    def hold(self) -> None:
        self.open.clear()

    def release(self) -> None:
        self.open.set()

    def decode(self, *args, **kw):
        if not self.open.wait(60):
            raise TimeoutError("HeldGen was never released")
        return self.gen.decode(*args, **kw)


class BrokenGen:
    def decode(self, *args, **kw):
        raise RuntimeError("the generator broke")


async def settle(app, pilot, timeout: float = TIMEOUT) -> None:
    """Wait until no run is in flight and the screen is idle."""
    t0 = time.monotonic()
    await pilot.pause()
    while app.running or app.refining:
        if time.monotonic() - t0 > timeout:
            raise AssertionError("the engine run did not finish")
        await pilot.pause(0.05)
    await pilot.pause()


def record_notes(app) -> list[tuple[str, str]]:
    """Record the app's notifications as (severity, message)."""
    notes = []
    orig = app.notify

    def notify(message, *, title="", severity="information", timeout=None, markup=True):
        notes.append((severity, f"{title}: {message}" if title else str(message)))
        return orig(message, title=title, severity=severity, timeout=timeout, markup=markup)

    app.notify = notify
    return notes


def drive(scenario, *, size=(120, 40), curve=CURVE, generator=GEN, hook=None, **kw):
    """Run `scenario(app, pilot, notes)` on a fresh app whose first run has finished."""

    kw.setdefault("refine", 0)  # the pool as synthesize makes it; refinement has its own tests

    async def main():
        app = SmoothSynthApp(curve, generator=generator, **kw)
        notes = record_notes(app)
        async with app.run_test(size=size, message_hook=hook) as pilot:
            await settle(app, pilot)
            result = await scenario(app, pilot, notes)
        return app, result

    return asyncio.run(main())


def expected_pool(preset="balanced", alpha=0.5, strategy="combined", curve=CURVE, gen=GEN):
    return engine.synthesize(curve, strategy=strategy, generator=gen, preset=preset, alpha=alpha, seed=0)


def csv_rows(rows) -> list[dict]:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return list(csv.DictReader(io.StringIO(buf.getvalue())))
