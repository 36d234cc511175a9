"""The hardware side: the ``Robot`` and ``Odometer`` boundaries and their drivers."""
