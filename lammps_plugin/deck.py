"""Execute a LAMMPS input deck command by command, so that the driver sees every ``run``.

LAMMPS's own reader (``lmp.file``) would run the deck in one go, and the driver could not
attach the electrostatic callback, chunk a run for its progress bar, stop rule and
checkpoints, or even know that a run happened.  :class:`Interpreter` reads the deck as
LAMMPS's input parser does (``&`` continuation, ``#`` comments outside quotes, triple-quoted
text) and hands each command to ``lmp.command`` — except the ones that steer the reading
itself, which it carries out with LAMMPS's semantics (LAMMPS manual: include, jump, label,
if, next, run):

* ``include FILE`` — the file's commands come next, then the rest of the current file;
* ``label L`` — a mark; ``jump FILE|SELF [L]`` — reading goes on in FILE (SELF: the current
  file) after ``label L`` (or from its top); the jump is skipped once after a ``next``
  exhausted one of its variables (LAMMPS deletes an exhausted variable: that is how the end
  of a loop is seen here);
* ``if COND then C1 C2 ... elif COND C ... else C ...`` — LAMMPS evaluates each condition
  itself (a native ``if`` that sets a flag), the chosen branch's commands are executed here
  one by one (so a ``run``, ``include`` or ``jump`` inside a branch is seen);
* ``run N [upto] [start/stop/pre/post ...] [every M C1 C2 ...]`` — handed to ``on_run(N, extra)``
  with N expanded by LAMMPS; ``every M`` is carried out as runs of M steps, each followed by
  the commands (as LAMMPS does it);
* ``quit`` ends the deck.

Variable substitution is always LAMMPS's own (each command is passed to LAMMPS as written).
A relative file name in ``include``/``jump`` is looked up in the working directory (LAMMPS's
rule) and then next to the file that names it (the driver runs in the run folder, so a deck
and the files it includes can sit together anywhere).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


class DeckSyntaxError(ValueError):
    """A deck LAMMPS would reject too (unknown label, unreadable file, malformed if/run)."""


def strip_comment(text: str) -> str:
    """Text up to the first ``#`` outside single, double or triple quotes."""
    i, quote = 0, None
    while i < len(text):
        if quote is None:
            if text.startswith('"""', i):
                quote, i = '"""', i + 3
                continue
            c = text[i]
            if c == "#":
                return text[:i]
            if c in "'\"":
                quote = c
        elif text.startswith(quote, i):
            i += len(quote)
            quote = None
            continue
        i += 1
    return text


def split_words(text: str) -> list[str]:
    """LAMMPS's word splitting: whitespace-separated, a quoted word (single, double or triple
    quotes) is one word with its quotes removed."""
    words, i, n = [], 0, len(text)
    while i < n:
        while i < n and text[i].isspace():
            i += 1
        if i >= n:
            break
        for q in ('"""', '"', "'"):
            if text.startswith(q, i):
                j = text.find(q, i + len(q))
                if j < 0:
                    raise DeckSyntaxError(f"unbalanced quote {q} in: {text.strip()}")
                words.append(text[i + len(q):j])
                i = j + len(q)
                break
        else:
            j = i
            while j < n and not text[j].isspace():
                j += 1
            words.append(text[i:j])
            i = j
    return words


def read_commands(text: str) -> list[str]:
    """The commands of an input text: continuation lines joined, comments removed, blank
    lines dropped; a triple-quoted word may span lines."""
    out, buf = [], ""
    lines = text.split("\n")
    i = 0
    while i < len(lines):
        line = lines[i]
        i += 1
        while strip_comment(line).count('"""') % 2 and i < len(lines):
            line += "\n" + lines[i]
            i += 1
        stripped = line.rstrip()
        if stripped.endswith("&"):
            buf += stripped[:-1] + " "
            continue
        cmd = strip_comment(buf + line).strip()
        buf = ""
        if cmd:
            out.append(cmd)
    if buf.strip():
        out.append(strip_comment(buf).strip())
    return out


@dataclass
class _Frame:
    path: Path
    commands: list[str]
    index: int = 0


class Interpreter:
    """Runs a deck through ``lmp`` command by command; ``on_run(nsteps_token, extra)`` is
    called for every ``run`` (``nsteps_token`` already expanded by LAMMPS, ``extra`` the rest
    of the command without ``every``)."""

    def __init__(self, lmp, on_run):
        self.lmp, self.on_run = lmp, on_run
        self.stack: list[_Frame] = []
        self.jump_skip = False
        self.done = False

    # -- reading ------------------------------------------------------------------
    def run_file(self, path) -> None:
        self._push(Path(path))
        while self.stack and not self.done:
            fr = self.stack[-1]
            if fr.index >= len(fr.commands):
                self.stack.pop()
                continue
            cmd = fr.commands[fr.index]
            fr.index += 1
            self.execute(cmd)

    def _resolve(self, name: str) -> Path:
        p = Path(name)
        if p.is_absolute() or p.exists():
            return p.resolve()
        if self.stack:
            q = self.stack[-1].path.parent / p
            if q.exists():
                return q.resolve()
        return p

    def _read(self, path: Path) -> list[str]:
        try:
            return read_commands(path.read_text())
        except OSError as exc:
            raise DeckSyntaxError(f"cannot open input file {path}: {exc.strerror}") from None

    def _push(self, path: Path) -> None:
        path = self._resolve(str(path))
        self.stack.append(_Frame(path, self._read(path)))

    def _expand(self, token: str) -> str:
        """A single word with LAMMPS's variable substitution applied."""
        self.lmp.command(f"variable __deck_word string {token}")
        value = self.lmp.extract_variable("__deck_word")
        self.lmp.command("variable __deck_word delete")
        return str(value)

    # -- commands -----------------------------------------------------------------
    def execute(self, cmd: str) -> None:
        words = cmd.split(None, 1)
        if not words:
            return
        head = words[0]
        if head == "include":
            w = split_words(cmd)
            if len(w) != 2:
                raise DeckSyntaxError(f"illegal include command: {cmd}")
            self._push(Path(self._expand(w[1])))
        elif head == "label":
            return
        elif head == "jump":
            self._jump(split_words(cmd))
        elif head == "if":
            self._if(cmd)
        elif head == "next":
            self._command(cmd)
            names = split_words(cmd)[1:]
            if any(not self.lmp.has_id("variable", v) for v in names):
                self.jump_skip = True
        elif head == "run":
            self._run(cmd)
        elif head == "quit":
            self.done = True
        else:
            self._command(cmd)

    def _command(self, cmd: str) -> None:
        if "\n" in cmd:
            self.lmp.commands_string(cmd)
        else:
            self.lmp.command(cmd)

    def _jump(self, w: list[str]) -> None:
        if len(w) not in (2, 3):
            raise DeckSyntaxError(f"illegal jump command: {' '.join(w)}")
        if self.jump_skip:
            self.jump_skip = False
            return
        target = self._expand(w[1])
        if target == "SELF":
            if not self.stack:
                raise DeckSyntaxError("jump SELF outside an input file")
            fr = self.stack[-1]
        else:
            path = self._resolve(target)
            fr = _Frame(path, self._read(path))
            if self.stack:
                self.stack[-1] = fr
            else:
                self.stack.append(fr)
        if len(w) == 2:
            fr.index = 0
            return
        label = self._expand(w[2])
        for k, c in enumerate(fr.commands):
            cw = c.split()
            if len(cw) == 2 and cw[0] == "label" and cw[1] == label:
                fr.index = k + 1
                return
        raise DeckSyntaxError(f"jump: label {label} was not found in {fr.path}")

    def _if(self, cmd: str) -> None:
        w = split_words(cmd)
        # if COND then C... [elif COND C...]* [else C...]
        if len(w) < 3 or w[2] != "then":
            raise DeckSyntaxError(f"illegal if command: {cmd}")
        current: list[str] = []
        branches, k = [(w[1], current)], 3
        while k < len(w):
            if w[k] == "elif":
                if k + 1 >= len(w):
                    raise DeckSyntaxError(f"illegal if command: {cmd}")
                current = []
                branches.append((w[k + 1], current))
                k += 2
            elif w[k] == "else":
                current = []
                branches.append((None, current))
                k += 1
            else:
                current.append(w[k])
                k += 1
        for cond, commands in branches:
            if cond is None or self._true(cond):
                for c in commands:
                    self.execute(c)
                    if self.done:
                        return
                return

    def _true(self, cond: str) -> bool:
        """LAMMPS's own verdict on an if condition (its substitution and operators)."""
        quote = '"' if '"' not in cond else '"""'
        self.lmp.command(f'if {quote}{cond}{quote} then "variable __deck_if equal 1" else "variable __deck_if equal 0"')
        value = float(self.lmp.extract_variable("__deck_if"))
        self.lmp.command("variable __deck_if delete")
        return value != 0.0

    def _run(self, cmd: str) -> None:
        w = split_words(cmd)
        if len(w) < 2:
            raise DeckSyntaxError(f"illegal run command: {cmd}")
        if "every" not in w[2:]:
            rest = cmd.split(None, 2)
            self.on_run(self._expand(w[1]), " " + rest[2] if len(rest) > 2 else "")
            return
        k = w.index("every", 2)
        if k + 1 >= len(w):
            raise DeckSyntaxError(f"illegal run command (every needs an interval): {cmd}")
        flags = w[2:k]
        every = int(round(float(self._expand(w[k + 1]))))
        commands = [c for c in w[k + 2:] if c != "NULL"]
        if every <= 0:
            raise DeckSyntaxError(f"illegal run command (every must be > 0): {cmd}")
        n = int(round(float(self._expand(w[1]))))
        if "upto" in flags:
            flags = [f for f in flags if f != "upto"]
            n -= int(self.lmp.get_thermo("step"))
        extra = (" " + " ".join(flags)) if flags else ""
        done = 0
        while done < n:
            m = min(every, n - done)
            self.on_run(str(m), extra)
            done += m
            for c in commands:
                self.execute(c)
                if self.done:
                    return
