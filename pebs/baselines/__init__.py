"""Scripted players (RLS, greedy, rash, static, random) and baseline methods."""
