"""The loader's size limits: raised from the command line (--max-record-mb) or a config
([import] max_record_mb), and a log beyond them refused in the words of whoever reads it
(the CLI's option; in the app, how to start it with that option), never the Python API's."""

from __future__ import annotations

from pathlib import Path

import pytest
from textual.widgets import Static

from lattune_tui.cli import main

from conftest import ROOT
from pilot_helpers import SIZE, make_app, plain, sync, until

BAD = ROOT / "tests" / "bad_logs"
RAISE = "raise the limit with --max-record-mb MB, or max_record_mb under [import] in the config"
TOTAL = "beyond the 1024 MiB the whole file may decompress to"


def refusal(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(argv) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    return line


def test_the_cli_says_its_own_option_and_takes_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = ["--out", str(tmp_path / "w.json")]
    said = refusal(["--batch", str(BAD / "gigantic_record.mcap"), *out], capsys)
    assert RAISE in said and "LoadLimits" not in said and "limits=" not in said
    # the chunk's 1 GiB is more than a record may hold, until the option raises that limit:
    # then the file's total is what stops it (before anything is decompressed)
    chunk = str(BAD / "huge_declared_chunk.mcap")
    assert "64 MiB a record may hold" in refusal(["--batch", chunk, *out], capsys)
    raised = refusal(["--batch", chunk, "--max-record-mb", "2048", *out], capsys)
    assert TOTAL in raised and "--max-decompressed-mb MB" in raised
    config = tmp_path / "big.toml"
    config.write_text("[import]\nmax_record_mb = 2048\n")
    assert TOTAL in refusal(["--batch", chunk, "--config", str(config), *out], capsys)
    assert not (tmp_path / "w.json").exists()


@sync
async def test_the_app_says_how_to_raise_the_limit_in_its_own_words(tmp_path: Path) -> None:
    app = make_app(tmp_path, BAD / "gigantic_record.mcap")
    async with app.run_test(size=SIZE) as pilot:
        status = app.screen.query_one("#open-status", Static)
        await until(pilot, lambda: "MiB" in plain(status), "the refusal")
        said = plain(status)
        assert "start lattune-tui with --max-record-mb MB" in said
        assert "[import] sets max_record_mb) and open the log again" in said
        assert "LoadLimits" not in said and "in the config" not in said
