"""The virtual device's end of a pseudo-terminal (non-blocking writes through a bounded queue) and its --link symlink."""

from __future__ import annotations

import collections
import fcntl
import os
import re
import select
import stat
import struct
import termios
import time
import tty
from pathlib import Path
from twin.errors import InputError

DRAIN_SETTLE_S = 0.1  # after the last write, for the kernel to hand the bytes to the serial end


# The names a pty's serial end gets (os.ttyname of os.openpty's slave): Linux devpts, macOS. Only a symlink to
# one of these is taken for one an earlier virtual device left, and replaced by --link.
PTY_PATH = re.compile(r"/dev/(pts/[0-9]+|ttys[0-9]+)")


class PtyPort:
    """The device's end of a pseudo-terminal: non-blocking writes through a bounded queue.

    The device keeps the serial end open itself, so the host may close and
    reopen it (upload, then capture) without the device seeing a hang-up.
    With wait_for_host (a replugged port), it holds the serial end only once
    the host has opened it (:meth:`host_opened`): until then the master
    reports a hang-up, which is how the device tells that nobody listens yet.
    """

    def __init__(self, link: str | Path | None = None, wait_for_host: bool = False):
        self.link = Path(link) if link else None
        if self.link:
            check_link(self.link)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # raw bytes both ways: no echo, no line editing, no CR/LF mapping
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.closed = False
        self.host_open = not wait_for_host
        if wait_for_host:
            os.close(self.slave)
            self.slave = -1
        self.queue: collections.deque[bytes] = collections.deque()
        self.queued_bytes = 0
        self.last_send = 0.0
        if self.link:
            try:
                make_link(self.link, self.path)
            except BaseException:
                self.close()
                raise

    def read(self) -> bytes:
        if self.closed:
            return b""
        try:
            return os.read(self.master, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: no reader has opened the serial end yet
            return b""

    def send(self, data: bytes, due_s: float = 0.0) -> None:
        """Queue data, to be written once time.monotonic() reaches due_s (0: at once; the queue stays in order)."""
        self.queue.append((data, due_s))
        self.queued_bytes += len(data)

    def next_due_s(self) -> float | None:
        """When the head of the queue may go (None: nothing queued)."""
        return self.queue[0][1] if self.queue else None

    def flush(self) -> None:
        """Write as much of the queue as is due and the pty takes now."""
        if self.closed:
            return
        now = time.monotonic()
        while self.queue:
            head, due_s = self.queue[0]
            if due_s > now:
                return
            try:
                n = os.write(self.master, head)
            except (BlockingIOError, InterruptedError):
                return
            self.queued_bytes -= n
            self.last_send = now = time.monotonic()
            if n < len(head):
                self.queue[0] = (head[n:], due_s)
                return
            self.queue.popleft()

    def host_opened(self) -> bool:
        """Whether the host has opened the serial end (always, unless made with wait_for_host); then the device holds it too."""
        if self.host_open or self.closed:
            return self.host_open
        poller = select.poll()
        poller.register(self.master, select.POLLIN)
        if any(ev & select.POLLHUP for _, ev in poller.poll(0)):
            return False  # no serial-end descriptor open anywhere
        self.slave = os.open(self.path, os.O_RDWR | os.O_NOCTTY)
        self.host_open = True
        return True

    def drained(self) -> bool:
        """Without waiting: the queue written, and the host has read it all (drain's test)."""
        self.flush()
        settled = time.monotonic() - self.last_send >= DRAIN_SETTLE_S
        return not self.queue and settled and self.unread_bytes() == 0

    def unread_bytes(self) -> int:
        """Bytes written into the pty that the host has not read yet."""
        buf = fcntl.ioctl(self.slave, termios.FIONREAD, b"\0\0\0\0")
        return struct.unpack("i", buf)[0]

    def drain(self, timeout_s: float) -> bool:
        """Wait until the host has read everything sent; False on timeout.

        The kernel moves bytes from the master to the serial end's buffer
        asynchronously, so an empty buffer right after a write proves nothing:
        the check also waits DRAIN_SETTLE_S after the last write.
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.drained():
                return True
            time.sleep(0.002)
        return False

    def close(self) -> None:
        """Remove the link (first: the port's name goes before the port, as a USB node does), then close the pty.

        The link is removed only while it still points at this pty: another device may have taken it over.
        """
        if self.closed:
            return
        self.closed = True
        if self.link:
            try:
                if os.readlink(self.link) == self.path:
                    os.unlink(self.link)
            except OSError:  # gone already, or no longer a link
                pass
        for fd in (self.master, self.slave):
            if fd < 0:
                continue
            try:
                os.close(fd)
            except OSError:
                pass
        self.queue.clear()
        self.queued_bytes = 0


def check_link(link: str | Path) -> None:
    """Refuse a --link path that holds anything but a symlink to a pty (which an earlier device left).

    Raises
    ------
    InputError
        The path is a file, a folder, or a link to anything other than a pty
        (a dangling link included: it may be the user's link to an unmounted
        disk), or its folder does not exist.
    """
    link = Path(link)
    try:
        st = os.lstat(link)
    except FileNotFoundError:
        if not link.parent.is_dir():
            raise InputError(f"--link {link}: folder {link.parent} does not exist") from None
        return
    except OSError as e:
        raise InputError(f"--link {link}: cannot look at it ({e.strerror})") from None
    if stat.S_ISLNK(st.st_mode):
        target = os.readlink(link)
        if PTY_PATH.fullmatch(target):
            return
        raise InputError(f"--link {link} is a symlink to {target}, not to a pty: refusing to replace it")
    kind = "folder" if stat.S_ISDIR(st.st_mode) else "file"
    raise InputError(f"--link {link} is an existing {kind}, not a symlink to a pty: refusing to replace it")


def make_link(link: Path, target: str) -> None:
    """Point the symlink at target, in one step (a temporary link renamed over the old one: never a moment without it)."""
    check_link(link)
    tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
    try:
        os.symlink(target, tmp)
        os.replace(tmp, link)
    except OSError as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise InputError(f"--link {link}: cannot make the link ({e.strerror})") from None
