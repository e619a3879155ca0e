"""API figure: round trips and telemetry throughput, from issue 6's `tools/bench_api.py`.

That tool starts `sea daemon --sim` as its own process and measures from client processes:
`ping` (`unsubscribe`, the lightest request), `status` and `set_estimator` round trips,
requests per second, telemetry at the loop rate, and the loop's lateness idle and under 20
flooding clients. It is loaded from the checkout's tools/ directory; without it (an installed
package) or in the tiny CI mode, the suite's own minimal measurement (`loop.gil_and_api`) stands.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType
from typing import Any

TOOL = Path(__file__).resolve().parents[3] / "tools" / "bench_api.py"


def load_tool(path: Path = TOOL) -> ModuleType | None:
    """tools/bench_api.py as a module, or None when it is not there."""
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location("sea_bench_api_tool", path)
    if spec is None or spec.loader is None:
        return None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def from_tool(r: dict[str, Any]) -> dict[str, Any]:
    """The `api` section from `bench_api.run()`'s result."""
    rtt = r["rtt_us"]
    tel = r["telemetry"]
    return {
        "rtt_p50_us": r["rtt_p50_us"],
        "rtt_p99_us": r["rtt_p99_us"],
        "op": "ping",
        "status_rtt_p50_us": rtt["status"]["p50"],
        "status_rtt_p99_us": rtt["status"]["p99"],
        "set_estimator_rtt_p50_us": rtt["set_estimator"]["p50"],
        "set_estimator_rtt_p99_us": rtt["set_estimator"]["p99"],
        "requests_per_s_one_client": r["requests_per_s_one_client"],
        "requests_per_s_flood": r["requests_per_s_flood"],
        "flood_clients": r["flood"]["clients"],
        "telemetry_records_per_s": tel["records_per_s"],
        "telemetry_rate_hz": tel["rate_hz"],
        "telemetry_bytes_per_s": tel["bytes_per_s"],
        "telemetry_dropped": tel["dropped"],
        "lateness_p99_idle_us": r["lateness_p99_idle_us"],
        "lateness_p99_flood_us": r["lateness_p99_flood_us"],
        "miss_rate_idle": r["loop_idle"]["miss_rate"],
        "miss_rate_flood": r["loop_flood"]["miss_rate"],
        "source": "tools/bench_api.py (sea daemon --sim in its own process, actuator inactive)",
    }


def measure(quick: bool) -> dict[str, Any] | None:
    """Run tools/bench_api.py (`quick`: 2 s phases); None when the tool is not available."""
    tool = load_tool()
    if tool is None:
        return None
    return from_tool(tool.run(quick=quick))
