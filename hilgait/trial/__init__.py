"""One trial: the plan, the sync and asyncio loops sharing it, its result (Eq. 2) and typed outcome."""
