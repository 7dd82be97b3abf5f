"""Seeing a run: Foxglove recordings (record), the exact replay of a fleet's run directory
(replay), animations (render), the live WebSocket view (live) and its assembly from a
running fleet's cell states (fleet_view). Consumes foresight.core.scene.StepState; never imports
the simulator or the fleet.
"""
