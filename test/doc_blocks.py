"""The code blocks of README.md and docs/*.md, as the tests that run them read them."""

from dataclasses import dataclass
from pathlib import Path
import re

from run_support import REPO

DOCUMENTS = (REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md')))
_FENCE = re.compile(r'^```(\w*)\s*$')


@dataclass(frozen=True)
class Block:
    """A fenced or indented (4 spaces) block of a Markdown file."""

    path: Path
    line: int  # 1-based line of its first line
    language: str  # a fence's info string; '' for indented blocks
    text: str  # its lines, the indentation removed

    @property
    def where(self) -> str:
        return f'{self.path.relative_to(REPO)}:{self.line}'

    def commands(self) -> list[str]:
        """Its commands: a line each, with more-indented lines joined to it, comments dropped."""
        commands: list[str] = []
        for line in self.text.splitlines():
            code = line.split(' #', 1)[0].rstrip() if not line.lstrip().startswith('#') else ''
            if line[:1].isspace() and commands:
                commands[-1] = f'{commands[-1]} {code.strip()}'.rstrip()
            elif code:
                commands.append(code)
        return commands


def blocks(path: Path) -> list[Block]:
    """Every fenced and indented code block of a Markdown file, in order."""
    lines = path.read_text().splitlines()
    found: list[Block] = []
    index = 0
    while index < len(lines):
        fence = _FENCE.match(lines[index])
        if fence:
            end = next(k for k in range(index + 1, len(lines)) if lines[k].startswith('```'))
            found.append(Block(path, index + 2, fence[1], '\n'.join(lines[index + 1:end])))
            index = end + 1
            continue
        if lines[index].startswith('    ') and (index == 0 or not lines[index - 1].strip()):
            end = index
            while end < len(lines) and (lines[end].startswith('    ') or not lines[end].strip()):
                end += 1
            while not lines[end - 1].strip():
                end -= 1
            text = '\n'.join(line[4:] for line in lines[index:end])
            found.append(Block(path, index + 1, '', text))
            index = end
            continue
        index += 1
    return found


def all_blocks() -> list[Block]:
    """The blocks of every document: README.md, then docs/*.md."""
    return [block for path in DOCUMENTS for block in blocks(path)]


def block_after(path: Path, marker: str) -> Block:
    """The first block of `path` after the line that contains `marker`."""
    lines = path.read_text().splitlines()
    start = next(k for k, line in enumerate(lines) if marker in line) + 1
    return next(block for block in blocks(path) if block.line > start)
