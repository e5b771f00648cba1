"""Learners of the one runner: name -> "module:Class" (each module also has ``validate(cfg)``)."""

ALGORITHMS = {"self_improve": "uav_torchrl.algorithms.self_improve:SelfImprove"}
