<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="SineSource" guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
    description="y = amplitude sin(2 pi frequency t), a C FMU written for the mgrs-fmu tests" variableNamingConvention="structured">
  <CoSimulation modelIdentifier="SineSource" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="amplitude" valueReference="0" causality="parameter" variability="fixed" description="amplitude">
      <Real start="1e-09" unit="m"/>
    </ScalarVariable>
    <ScalarVariable name="frequency" valueReference="1" causality="parameter" variability="fixed" description="frequency">
      <Real start="0.5" unit="Hz"/>
    </ScalarVariable>
    <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" initial="calculated" description="output">
      <Real unit="m"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="3" dependencies=""/></Outputs>
    <InitialUnknowns><Unknown index="3" dependencies=""/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
