"""Drives `evgest-acquire takes` from a real terminal (a pseudo-terminal), as an operator
would: space starts a take, space ends it, 2 switches the class, q quits. Between the two
presses of each take it runs the replay command given after `--`.

usage: keys_in_a_terminal.py ACQUIRE_BINARY TAKES_ARGS... -- REPLAY_COMMAND...
Prints everything the recorder drew; exits with the recorder's status.
"""
import os
import pty
import subprocess
import sys
import time

split = sys.argv.index("--")
recorder, replay = sys.argv[1:split], sys.argv[split + 1:]
pid, fd = pty.fork()
if pid == 0:
    os.execv(recorder[0], recorder)

seen = b""


def read_until(text: bytes, within: float = 15.0):
    global seen
    deadline = time.time() + within
    while text not in seen:
        if time.time() > deadline:
            sys.stdout.write(seen.decode(errors="replace"))
            sys.exit(f"timed out waiting for {text!r}")
        try:
            seen += os.read(fd, 4096)
        except OSError:
            break


read_until(b"ready")
for key in (b"1", b"2"):
    os.write(fd, key)
    read_until(b"takes of '" + (b"idle" if key == b"1" else b"pick") + b"'")
    os.write(fd, b" ")
    read_until(b"recording")
    subprocess.run(replay, check=True, capture_output=True)
    time.sleep(0.3)
    os.write(fd, b" ")
    read_until(b"space for the next take", within=10)
    sys.stdout.write(seen.decode(errors="replace"))
    seen = b""
os.write(fd, b"q")
_, status = os.waitpid(pid, 0)
try:
    while True:
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        seen += chunk
except OSError:
    pass
sys.stdout.write(seen.decode(errors="replace"))
sys.exit(os.waitstatus_to_exitcode(status))
