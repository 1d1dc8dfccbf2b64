"""A vehicle's payload: the camera and the gimbal it sits on, MAVLink components of their own.

:mod:`sim_vehicle.payload.camera` is the camera (component 100), :mod:`sim_vehicle.payload.gimbal`
the pointing the world steps, :mod:`sim_vehicle.payload.gimbal_device` the gimbal device
(component 154); its gimbal manager is the autopilot's (:mod:`sim_vehicle.vehicle.gimbal_manager`,
component 1, as ArduPilot has it). Import the modules
themselves: the package re-exports nothing, so the world (:mod:`sim_vehicle.world`) imports the
gimbal without importing the camera.
"""
