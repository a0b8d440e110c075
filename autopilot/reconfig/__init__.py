"""Reconfigurable flight control (issue 11): the LQR redesign on the estimated model
(:mod:`.redesign`, :mod:`.manager`) and the fault monitor (:mod:`.monitor`)."""
