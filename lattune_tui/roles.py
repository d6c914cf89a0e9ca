"""A campaign's roles and groups changed after it opened, from its drive summary: per listing
of a log (its segments change together, as a manifest gives a role and group per log), and
J at the start weights made again by the run's own path (:class:`.messages.RunRequest`,
through the engine's :func:`lattune_core.campaign.costed`), so what is said is what a run
would tune.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from lattune_core.campaign import CampaignDrive
from lattune_core.config import TuningConfig

from .format import number, plural
from .messages import RunRequest

OTHER_ROLE = {"train": "validation", "validation": "train"}
ROLE_WORDS = {"train": "train (tuned on)", "validation": "validation (scored after the run)"}


def listing(campaign: Sequence[CampaignDrive], index: int) -> range:
    """The drives of the log's listing that holds drive ``index``: its segments, from the
    listing's first (segment 0) to the next listing's."""
    start = index
    while start > 0 and campaign[start].segment > 0:
        start -= 1
    end = index + 1
    while end < len(campaign) and campaign[end].segment > 0:
        end += 1
    return range(start, end)


def changed(
    campaign: Sequence[CampaignDrive], index: int, *, role: str | None = None, group: str = ""
) -> tuple[CampaignDrive, ...]:
    """The campaign with the listing of drive ``index`` given ``role``, or else ``group``
    (blank: the log is its own group, as it opens by default)."""
    drives = list(campaign)
    for i in listing(campaign, index):
        d = drives[i]
        given = {"role": role} if role is not None else {"group": group or d.path}
        drives[i] = dataclasses.replace(d, **given)
    return tuple(drives)


def change_words(campaign: Sequence[CampaignDrive], index: int) -> str:
    """What the listing of drive ``index`` is now: ``road3.mcap: validation (scored after
    the run), group days``."""
    d = campaign[index]
    group = "its own group" if d.group == d.path else f"group {d.group}"
    return f"{Path(d.path).name}: {ROLE_WORDS[d.role]}, {group}"


def start_cost(campaign: Sequence[CampaignDrive], config: TuningConfig) -> str:
    """J at the draft's start weights on the campaign's training drives and on its
    validation drives, as a run would count them, in words."""
    request = RunRequest(tuple(campaign), config)
    parts = []
    for role, costed in (("training", request.train), ("validation", request.validation)):
        if costed:
            problem = config.problem(tuple(d.drive for d in costed))
            j = sum(run.cost for run in problem.evaluate(problem.bounds.p0))
            drives = plural(len(costed), f"{role} drive") if len(costed) > 1 else f"{role} drive"
            parts.append(f"{number(j, 4)} on the {drives}")
    return "J at the start weights: " + ", ".join(parts)
