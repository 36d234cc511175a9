"""Trials: scoring (Eq. 2), running one gait on a ``Robot``, and sessions."""
