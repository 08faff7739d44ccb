"""Lossy WiFi: the two aPads' and the shore's brokers as separate hosts (network namespaces on
a bridge), each link dropping 10 % of its packets each way with nftables, then one aPad cut off
for 35 s: the fault suite's case (``swarmdock.tools.faults.lossy_wifi_case``), at 10 % here.
Requests are served with no double claim and none lost; the cut-off aPad catches up after the
heal. Needs root and nft (see ``swarmdock.tools.netns``)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from swarmdock.tools import netns
from swarmdock.tools.faults import lossy_wifi_case

from .conftest import heavy

WHY_NOT = netns.why_not()
pytestmark = pytest.mark.skipif(bool(WHY_NOT), reason=WHY_NOT or "-")

#: each link's loss each way, in %; SWARMDOCK_LOSS_PERCENT=20 or 30 runs the same by hand
#: (``swarmdock faults`` runs 10, 20 and 30)
LOSS = int(os.environ.get("SWARMDOCK_LOSS_PERCENT", "10"))


@heavy
@pytest.mark.timeout(600)  # ~80-100 s at 10 % loss; far longer at 20-30 %
def test_lossy_links_and_a_long_partition_lose_no_request_and_never_double_claim(
    tmp_path: Path,
) -> None:
    case = lossy_wifi_case(tmp_path, LOSS, print)
    assert case.passed, case.detail
    assert case.requests_lost == 0 and case.double_claims == 0, case
