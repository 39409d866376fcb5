"""Baselines, each a small delta on `ccfdm.sac.SACAgent`: SAC-pixel, SAC-state, RAD, CURL, DrQ."""
