"""Choose a drive log: a directory tree of logs (.mcap, Apollo .record), the recently opened ones,
or a typed path.

Several logs open at once as a campaign: mark files in the tree (**m**) and open
the marked ones (**c**), open every log of a folder (**d**), or open a manifest
(a ``.toml`` or ``.csv`` naming the logs, with their groups and roles).

A log that cannot be loaded leaves the user here with the loader's message, so
the next file is one key away. A damaged one can be opened without its damaged
parts, but only when the user asks for that: its key appears with the message.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from pathlib import Path
from typing import ClassVar

from rich.style import Style
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Container
from textual.screen import Screen
from textual.widgets import DirectoryTree, Header, Input, OptionList, Static, Tree
from textual.widgets.directory_tree import DirEntry
from textual.widgets.option_list import Option
from textual.widgets.tree import TreeNode

from lattune_core.campaign import MANIFEST_SUFFIXES
from lattune_core.io.load import is_log_name
from lattune_core.io.mcap_container import BAG_METADATA

from ..format import display_path, plural
from ..messages import CampaignChosen, LogChosen
from ..widgets.field import Field
from ..widgets.footer import Footer
from .campaign import CampaignScreen
from .styled_once import StyledOnce


def tree_title(root: Path) -> str:
    where = display_path(root)
    return f"Drive logs in {'the working directory' if where == '.' else where}"


# A key that no field types, so it works wherever the focus is.
USE_INTACT = Binding("ctrl+o", "use_intact", "Use intact parts", id="open.use_intact")


MANIFEST_PEEK = 4096  # bytes of a .toml/.csv read to tell a manifest from another file
SEARCH_DEPTH = 3  # folders below a folder that are looked into for a log
SEARCH_ENTRIES = 5000  # entries looked at per folder before it is shown anyway


def holds_logs(directory: Path, depth: int = SEARCH_DEPTH) -> bool:
    """Whether ``directory`` has a drive log in it or in a folder ``depth`` levels below.

    The search is bounded: a folder too big to look through is shown rather than hidden.
    """
    budget = SEARCH_ENTRIES
    level = [directory]
    for _ in range(depth + 1):
        below = []
        for folder in level:
            try:
                with os.scandir(folder) as entries:
                    for entry in entries:
                        budget -= 1
                        if budget < 0:
                            return True
                        if entry.name.startswith("."):
                            continue
                        if entry.is_dir():
                            below.append(Path(entry.path))
                        elif is_log_name(entry.name):
                            return True
            except OSError:
                continue
        level = below
    return False


def is_manifest(path: Path) -> bool:
    """Whether ``path`` looks like a campaign manifest: TOML ``[[drive]]`` tables, or a CSV
    whose header names a ``path`` column (a config file is a .toml too, and is not shown)."""
    suffix = path.suffix.lower()
    if suffix not in MANIFEST_SUFFIXES:
        return False
    try:
        with open(path, encoding="utf-8", errors="replace") as stream:
            head = stream.read(MANIFEST_PEEK)
    except OSError:
        return False
    if suffix == ".toml":
        return "[[drive]]" in head
    header = head.splitlines()[0] if head else ""
    return "path" in [column.strip().lower() for column in header.split(",")]


def shown(path: Path) -> bool:
    """A log, a manifest, or a folder holding logs; never a hidden entry."""
    if path.name.startswith("."):
        return False
    if path.is_dir():
        return holds_logs(path)
    return is_log_name(path.name) or is_manifest(path)


class LogTree(DirectoryTree):
    """Drive logs, manifests and the folders that hold logs, with plain-text icons for any terminal.

    An expanded folder is scrolled into view with its contents, so that at 80×24 the
    files it holds are on the screen. Marked logs (``marked``, in the order marked) show a tick.
    """

    ICON_NODE = "▸ "
    ICON_NODE_EXPANDED = "▾ "
    ICON_FILE = "  "
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("backspace", "parent", "Up", id="open.parent"),
        Binding("m", "mark", "Mark", id="open.mark"),
        Binding("c", "open_marked", "Open marked", id="open.marked"),
        Binding(
            "d", "open_folder", "Folder", tooltip="open every log of the folder", id="open.folder"
        ),
        Binding("r", "refresh_tree", "Refresh", id="open.refresh"),
    ]

    def __init__(self, path: Path, *, id: str | None = None) -> None:
        super().__init__(path, id=id)
        self.marked: list[Path] = []
        self._folded: set[Path] = set()  # folders the user closed: read again when reopened

    def filter_paths(self, paths: Iterable[Path]) -> Iterable[Path]:
        """Runs on the tree's loading thread, so looking into folders does not block the UI."""
        return [p for p in paths if shown(p)]

    def render_label(self, node: TreeNode[DirEntry], base_style: Style, style: Style) -> Text:
        label = super().render_label(node, base_style, style)
        if node.data is not None and Path(node.data.path) in self.marked:
            return Text("✓", style="bold") + label[1:]
        return label

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "open_marked":
            return bool(self.marked)
        return True

    def action_mark(self) -> None:
        """Mark the log under the cursor for a campaign, or unmark it."""
        node = self.cursor_node
        if node is None or node.data is None or node.allow_expand:
            return
        path = Path(node.data.path)
        if not is_log_name(path.name):
            self.notify("only drive logs (.mcap, Apollo .record) can be marked", severity="warning")
            return
        if path in self.marked:
            self.marked.remove(path)
        else:
            self.marked.append(path)
        node.refresh()
        self.refresh_bindings()
        self.border_subtitle = f"{plural(len(self.marked), 'log')} marked" if self.marked else None

    def clear_marks(self) -> None:
        self.marked.clear()
        self.border_subtitle = None
        self.refresh()
        self.refresh_bindings()

    def action_open_marked(self) -> None:
        """The marked logs' roles and groups first, then the campaign (CampaignScreen)."""
        if self.marked:
            self.app.push_screen(CampaignScreen(tuple(self.marked)))

    def action_open_folder(self) -> None:
        """Every log in the folder under the cursor (or holding the file under it)."""
        node = self.cursor_node
        if node is None or node.data is None:
            folder = Path(self.path)
        else:
            path = Path(node.data.path)
            folder = path if node.allow_expand else path.parent
        self.post_message(CampaignChosen((folder,)))

    def on_tree_node_collapsed(self, event: Tree.NodeCollapsed[DirEntry]) -> None:
        if event.node.data is not None:
            self._folded.add(Path(event.node.data.path))

    def on_tree_node_expanded(self, event: Tree.NodeExpanded[DirEntry]) -> None:
        """Show the folder's entries; a folder the user closed and opens again is read again.

        (Only those: a reload expands the open folders below again, which must not reload.)
        """
        node = event.node
        if node.data is not None and Path(node.data.path) in self._folded:
            self._folded.discard(Path(node.data.path))
            self.reload_node(node)
        self._show_when_loaded(node, time.monotonic() + 2.0)

    def action_refresh_tree(self) -> None:
        """Read every open folder again: logs and folders made since appear, gone ones go."""
        self.reload()

    def _show_when_loaded(self, node: TreeNode[DirEntry], deadline: float) -> None:
        """Once the folder's entries are in the tree, scroll so that they all show."""
        if not node.children and time.monotonic() < deadline:
            self.set_timer(0.05, lambda: self._show_when_loaded(node, deadline))
            return
        last = node.line + len(node.children)
        height = self.scrollable_content_region.height
        if node.line >= 0 and last >= self.scroll_y + height:
            self.scroll_to(y=min(node.line, last - height + 1), animate=False)

    def action_parent(self) -> None:
        """Re-root the tree one directory up."""
        self.path = Path(self.path).expanduser().resolve().parent
        self.border_title = tree_title(self.path)


class OpenScreen(StyledOnce, Screen[None]):
    """The first screen: where the drive log comes from."""

    HELP = """\
Pick a drive log (`.mcap`: lattune's layout or a ROS 2 bag; an Apollo `.record`) to tune
on, or several as a campaign.

- **Tree**: arrow keys move, Enter opens a file or a folder, Backspace goes up a folder,
  **r** reads the folders again (a folder opened again is read again too).
  **m** marks a log, **c** opens the marked logs as one campaign (each log's role,
  train or validation, and group chosen first), **d** opens every log
  of the folder under the cursor. A *manifest* (`.toml` with `[[drive]]` tables, or `.csv`
  with a `path` column; optional `group` and `role` = `train` / `validation`) opens the
  campaign it names.
- **Recent**: the logs you opened before, most recent first.
- **Path**: type a file path (a rosbag2 folder, with its `metadata.yaml`, opens as the bag;
  another folder is shown in the tree) and press Enter.

A file that is not a usable drive log shows the loader's reason below; nothing is lost.
A file that is damaged in places can still be tuned on without them: **Ctrl+O**
(*Use intact parts*) opens it again, leaving the damaged parts out, and the
drive summary notes what was left out.
"""

    BINDINGS: ClassVar[list[BindingType]] = [
        # short names: with a log open, every key and help fit in 80 columns
        Binding("escape", "app.resume", "Back", tooltip="back to the drive", id="open.resume"),
        Binding("ctrl+g", "focus_path", "Path", tooltip="type a path", id="open.path"),
        USE_INTACT,
    ]

    def __init__(self, root: Path, recent: list[Path]) -> None:
        super().__init__()
        self.root = root
        self.recent = recent
        self.damaged: Path | None = None

    def compose(self) -> ComposeResult:
        yield Header()
        with Container(id="open-body"):
            root = self.root.expanduser().resolve()
            tree = LogTree(root, id="tree")
            tree.border_title = tree_title(root)
            yield tree
            recent = OptionList(id="recent", compact=True)
            recent.border_title = "Recent"
            yield recent
        yield Field(
            placeholder="or type a path to a log or a manifest and press Enter",
            compact=True,
            id="path",
        )
        yield Static("", id="open-status")
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = "Open a drive log"
        self.set_recent(self.recent)
        self.query_one("#tree").focus()

    def set_recent(self, recent: list[Path]) -> None:
        """Show ``recent`` (logs, folders of logs, manifests); those gone are listed but
        cannot be chosen."""
        self.recent = recent
        options = self.query_one("#recent", OptionList)
        options.clear_options()
        if not recent:
            options.add_option(Option("no recent logs yet", disabled=True))
        for path in recent:
            label = display_path(path)
            exists = path.exists()
            options.add_option(
                Option(label if exists else f"{label} (missing)", id=str(path), disabled=not exists)
            )

    def show_status(self, text: str, *, error: bool = False, damaged: Path | None = None) -> None:
        """Show ``text``; ``damaged``: the file it is about can be opened without its damage."""
        self.damaged = damaged
        self.refresh_bindings()
        if damaged is not None:
            key = self.app.get_key_display(USE_INTACT)
            text += f"\n{key}: tune on the intact parts only; what is left out is noted."
        status = self.query_one("#open-status", Static)
        status.update(Text(text))  # a message, not markup: a path or hint may hold [brackets]
        status.set_class(error, "-error")
        status.border_title = "Cannot open this log" if error else None
        status.display = bool(text)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "use_intact":
            return self.damaged is not None
        return True

    def clear_marks(self) -> None:
        """The marked logs were opened (or another log was): start the next choice afresh."""
        self.query_one("#tree", LogTree).clear_marks()

    def action_use_intact(self) -> None:
        """Open the damaged file again, this time leaving its damaged parts out."""
        if self.damaged is not None:
            self.post_message(LogChosen(self.damaged, use_intact=True))

    def action_focus_path(self) -> None:
        # now, not queued: the path typed right after Ctrl+G must land in the field
        self.set_focus(self.query_one("#path", Input))

    def on_directory_tree_file_selected(self, event: DirectoryTree.FileSelected) -> None:
        event.stop()
        self.post_message(LogChosen(Path(event.path)))

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        if event.option.id is not None:
            self.post_message(LogChosen(Path(event.option.id)))

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        text = event.value.strip()
        if not text:
            return
        path = Path(text).expanduser()
        if path.is_dir() and not (path / BAG_METADATA).is_file():  # a bag's folder is one log
            tree = self.query_one("#tree", LogTree)
            tree.path = path.resolve()
            tree.border_title = tree_title(tree.path)
            tree.focus()
            return
        self.post_message(LogChosen(path))
