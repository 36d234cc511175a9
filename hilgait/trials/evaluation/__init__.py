"""Evaluation backends behind the session's ``Evaluator``: the twin (serial, pool, Ray) and the rig."""
