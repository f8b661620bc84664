"""A command run as its own process, its stderr read line by line as it comes (no sleeps: a
test waits for the line it needs)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable


class Proc:
    """A command's process with its stderr read line by line as it comes."""

    def __init__(self, proc: asyncio.subprocess.Process) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._changed = asyncio.Event()
        assert proc.stderr is not None
        self.reader = asyncio.get_running_loop().create_task(self._read(proc.stderr))

    @classmethod
    async def start(cls, *argv: str, preexec_fn: Callable[[], None] | None = None) -> Proc:
        proc = await asyncio.create_subprocess_exec(
            *argv, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, preexec_fn=preexec_fn
        )
        return cls(proc)

    async def _read(self, stream: asyncio.StreamReader) -> None:
        while line := (await stream.readline()).decode():
            self.lines.append(line)
            self._changed.set()

    async def wait_line(self, text: str, timeout_s: float = 60.0) -> None:
        async def scan() -> None:
            while not any(text in line for line in self.lines):
                self._changed.clear()
                await self._changed.wait()

        await asyncio.wait_for(scan(), timeout_s)

    async def finish(self, timeout_s: float) -> tuple[int, str, str]:
        """Exit code, stdout, stderr."""
        assert self.proc.stdout is not None
        out = await asyncio.wait_for(self.proc.stdout.read(), timeout_s)
        rc = await asyncio.wait_for(self.proc.wait(), timeout_s)
        await asyncio.wait_for(self.reader, 5.0)
        return rc, out.decode(), "".join(self.lines)

    async def kill(self) -> None:
        if self.proc.returncode is None:
            self.proc.kill()
            await self.proc.wait()
        self.reader.cancel()
