<?xml version="1.0" encoding="UTF-8" standalone="yes"?>
<!-- The cell's RSI context (KR C4, RSI 3.x / 4.x), the objects and the parameters the cell's
     RSI driver reads. Build the same signal flow in RSIVisual (it writes cell_rsi.rsi,
     cell_rsi.rsi.diagram and this cell_rsi.rsi.xml with its own ParamIDs), then check that
     the parameter values below are the ones it wrote:

       ETHERNET1 out 1..6 (RKorr X..C) -> LIMIT1..6 -> POSCORR1 in 1..6
       ETHERNET1 out 7 (Stop)          -> STOP1
       POSCORRMON1 watches the total correction and stops RSI beyond it.

     Lengths in mm, angles in degrees. The POSCORR range is around the start pose of
     cell_rsi.src: every motion of the cell happens within it. -->
<RSIObjects xsi:noNamespaceSchemaLocation="/Roboter/Config/System/Common/Schemes/RSIContext.xsd" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance">
  <RSIObject ObjType="ETHERNET" ObjTypeID="64" ObjID="ETHERNET1">
    <Parameters>
      <Parameter Name="ConfigFile" ParamValue="cell_rsi_ethernet.xml" IsRuntime="false" />
      <Parameter Name="Timeout" ParamValue="100" />
      <Parameter Name="Flag" ParamValue="1" />
      <Parameter Name="Precision" ParamValue="4" />
    </Parameters>
  </RSIObject>
  <!-- Per-cycle bounds of the increments: 1 mm and 0.2 degrees per 4 ms. -->
  <RSIObject ObjType="LIMIT" ObjTypeID="39" ObjID="LIMIT1">
    <Inputs><Input InIdx="1" OutObjID="ETHERNET1" OutIdx="1" /></Inputs>
    <Parameters><Parameter Name="LowerLimit" ParamValue="-1.0" /><Parameter Name="UpperLimit" ParamValue="1.0" /></Parameters>
  </RSIObject>
  <RSIObject ObjType="LIMIT" ObjTypeID="39" ObjID="LIMIT2">
    <Inputs><Input InIdx="1" OutObjID="ETHERNET1" OutIdx="2" /></Inputs>
    <Parameters><Parameter Name="LowerLimit" ParamValue="-1.0" /><Parameter Name="UpperLimit" ParamValue="1.0" /></Parameters>
  </RSIObject>
  <RSIObject ObjType="LIMIT" ObjTypeID="39" ObjID="LIMIT3">
    <Inputs><Input InIdx="1" OutObjID="ETHERNET1" OutIdx="3" /></Inputs>
    <Parameters><Parameter Name="LowerLimit" ParamValue="-1.0" /><Parameter Name="UpperLimit" ParamValue="1.0" /></Parameters>
  </RSIObject>
  <RSIObject ObjType="LIMIT" ObjTypeID="39" ObjID="LIMIT4">
    <Inputs><Input InIdx="1" OutObjID="ETHERNET1" OutIdx="4" /></Inputs>
    <Parameters><Parameter Name="LowerLimit" ParamValue="-0.2" /><Parameter Name="UpperLimit" ParamValue="0.2" /></Parameters>
  </RSIObject>
  <RSIObject ObjType="LIMIT" ObjTypeID="39" ObjID="LIMIT5">
    <Inputs><Input InIdx="1" OutObjID="ETHERNET1" OutIdx="5" /></Inputs>
    <Parameters><Parameter Name="LowerLimit" ParamValue="-0.2" /><Parameter Name="UpperLimit" ParamValue="0.2" /></Parameters>
  </RSIObject>
  <RSIObject ObjType="LIMIT" ObjTypeID="39" ObjID="LIMIT6">
    <Inputs><Input InIdx="1" OutObjID="ETHERNET1" OutIdx="6" /></Inputs>
    <Parameters><Parameter Name="LowerLimit" ParamValue="-0.2" /><Parameter Name="UpperLimit" ParamValue="0.2" /></Parameters>
  </RSIObject>
  <RSIObject ObjType="POSCORR" ObjTypeID="27" ObjID="POSCORR1">
    <Inputs>
      <Input InIdx="1" OutObjID="LIMIT1" OutIdx="1" />
      <Input InIdx="2" OutObjID="LIMIT2" OutIdx="1" />
      <Input InIdx="3" OutObjID="LIMIT3" OutIdx="1" />
      <Input InIdx="4" OutObjID="LIMIT4" OutIdx="1" />
      <Input InIdx="5" OutObjID="LIMIT5" OutIdx="1" />
      <Input InIdx="6" OutObjID="LIMIT6" OutIdx="1" />
    </Inputs>
    <Parameters>
      <Parameter Name="LowerLimX" ParamValue="-800.0" />
      <Parameter Name="LowerLimY" ParamValue="-800.0" />
      <Parameter Name="LowerLimZ" ParamValue="-800.0" />
      <Parameter Name="UpperLimX" ParamValue="800.0" />
      <Parameter Name="UpperLimY" ParamValue="800.0" />
      <Parameter Name="UpperLimZ" ParamValue="800.0" />
      <Parameter Name="MaxRotAngle" ParamValue="60.0" />
      <Parameter Name="RefCorrSys" ParamValue="1" />  <!-- #BASE -->
    </Parameters>
  </RSIObject>
  <RSIObject ObjType="POSCORRMON" ObjTypeID="81" ObjID="POSCORRMON1">
    <Parameters>
      <Parameter Name="MaxTrans" ParamValue="1200.0" />
      <Parameter Name="MaxRotAngle" ParamValue="65.0" />
    </Parameters>
  </RSIObject>
  <RSIObject ObjType="STOP" ObjTypeID="31" ObjID="STOP1">
    <Inputs><Input InIdx="1" OutObjID="ETHERNET1" OutIdx="7" /></Inputs>
  </RSIObject>
</RSIObjects>
