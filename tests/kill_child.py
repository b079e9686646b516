"""Child process for the kill-and-resume test: ``jaxsal sweep`` that SIGKILLs itself from a hook.

Usage: python kill_child.py N -- <jaxsal sweep arguments>

After the N-th result file is written (``jaxsal.sweep.store.Store.save``), the
process sends itself SIGKILL: the kill lands at a known point, not after a
race with a poller.
"""

import os
import signal
import sys

from jaxsal.cli import main
from jaxsal.sweep import store

after = int(sys.argv[1])
argv = sys.argv[sys.argv.index("--") + 1 :]
save = store.Store.save
count = [0]


def save_then_maybe_die(self, sequence, rec):
    save(self, sequence, rec)
    count[0] += 1
    if count[0] == after:
        os.kill(os.getpid(), signal.SIGKILL)


store.Store.save = save_then_maybe_die
sys.exit(main(argv))
