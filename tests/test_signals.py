"""trapctl.signals: SIGTERM raised as an interrupt, and both signals held around foreign code.

Each check runs in a fresh interpreter, whose main thread is the one Python runs signal
handlers in; the signals are real ones, sent to that process by itself.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap


def run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=60)


def test_sigterm_is_raised_as_terminated_and_the_handler_put_back() -> None:
    p = run("""
        import os, signal
        from trapctl.signals import Terminated, catch_sigterm, restore_sigterm
        previous = catch_sigterm()
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10**7):
                pass
            print("not raised")
        except Terminated as exc:
            print("terminated", isinstance(exc, KeyboardInterrupt))
        restore_sigterm(previous)
        print(signal.getsignal(signal.SIGTERM) is signal.SIG_DFL)
    """)
    assert p.returncode == 0 and p.stdout.split() == ["terminated", "True", "True"], p.stdout + p.stderr


def test_held_signals_wait_for_deliver() -> None:
    p = run("""
        import os, signal
        from trapctl.signals import HeldSignals
        seen = []
        with HeldSignals() as held:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10**6):
                pass
            seen.append("held")
            try:
                held.deliver()
            except KeyboardInterrupt:
                seen.append("delivered")
        print(" ".join(seen), signal.getsignal(signal.SIGINT) is signal.default_int_handler)
    """)
    assert p.returncode == 0 and p.stdout.split() == ["held", "delivered", "True"], p.stdout + p.stderr
