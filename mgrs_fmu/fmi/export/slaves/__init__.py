"""The project's FMU slaves, one module a kind, each a thin adapter over an object of
``models/`` or ``estimators/`` (no physics here): :mod:`.plant_slave`, :mod:`.estimator_slave`,
:mod:`.controller_slave`, :mod:`.spacecraft_slave`, and :mod:`.passthrough_slave` (a step that
does nothing but copy: the FMI machinery's floor). ``SLAVES`` maps a kind to (module, class, model name)."""

SLAVES = {
    "plant": ("plant_slave", "PlantSlave", "MgrsPlant"),
    "estimator": ("estimator_slave", "EstimatorSlave", "MgrsEstimator"),
    "controller": ("controller_slave", "ControllerSlave", "MgrsController"),
    "spacecraft": ("spacecraft_slave", "SpacecraftSlave", "MgrsSpacecraft"),
    "passthrough": ("passthrough_slave", "PassThroughSlave", "MgrsPassThrough"),
}

__all__ = ["SLAVES"]
