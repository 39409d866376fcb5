"""Baselines, each a small delta on `ccfdm.harness.sac.SACAgent`: SAC-pixel, SAC-state, RAD, CURL, DrQ."""
