"""Preloaded by the sweep's fork server only: the fork server is SIGKILLed when the thread that started it exits.

The runner names this module in the fork server's preload list only while it starts the fork server itself, from
the main thread (whose exit is the process's): a fork server tied to another thread could die with that thread
while a later pool still forks from it. Without this the fork server outlives a SIGKILLed sweep for as long as any
of its children does. Importing the module anywhere else does nothing.
"""

from __future__ import annotations

from shiftrl._lifeline import in_fork_server_preload, set_parent_death_signal

if in_fork_server_preload():
    set_parent_death_signal()
