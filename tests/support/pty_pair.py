"""A pseudo-terminal pair bridged back to back (what `socat pty,raw pty,raw` does),
for the serial-link test: prints the two slave paths, one per line, then copies bytes
between the two masters until stdin closes. Standard library only."""
import os
import select
import sys
import tty

m1, s1 = os.openpty()
m2, s2 = os.openpty()
for fd in (s1, s2):
    tty.setraw(fd)
print(os.ttyname(s1), flush=True)
print(os.ttyname(s2), flush=True)
peer = {m1: m2, m2: m1}
stdin = sys.stdin.fileno()
while True:
    ready, _, _ = select.select([m1, m2, stdin], [], [], 30.0)
    if not ready:
        break  # nobody talks for 30 s: the test is gone
    for fd in ready:
        if fd == stdin:
            if not os.read(stdin, 1024):
                sys.exit(0)
            continue
        try:
            data = os.read(fd, 4096)
        except OSError:
            continue
        os.write(peer[fd], data)
