"""flexarm_env: the gravity-loaded flexible link, its actuator, sensors, scenarios and FlexArm-v1.

``import flexarm_env`` registers ``FlexArm-v1`` with Gymnasium (lazy string entry point).
"""

from gymnasium.envs.registration import register

from flexarm_env import presets
from flexarm_env.config import EnvConfig
from flexarm_env.params import TABLE1_PAYLOADS, FaultParams, LinkParams, MotorParams, RewardParams, SensorParams
from flexarm_env.recording import Recording, record, record_batch
from flexarm_env.scenarios import SCENARIOS, HammerHit, PayloadEvent, Scenario, make_scenario

register(
    id="FlexArm-v1",
    entry_point="flexarm_env.env:FlexArmEnv",
    vector_entry_point="flexarm_env.vector_env:FlexArmVectorEnv",
)

__all__ = [
    "TABLE1_PAYLOADS",
    "EnvConfig",
    "FaultParams",
    "RewardParams",
    "presets",
    "record_batch",
    "LinkParams",
    "MotorParams",
    "SensorParams",
    "Recording",
    "record",
    "SCENARIOS",
    "HammerHit",
    "PayloadEvent",
    "Scenario",
    "make_scenario",
]
