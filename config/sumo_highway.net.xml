<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-15T04:15:44.882544+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="config/highway.nod.xml"/>
        <edge-files value="config/highway.edg.xml"/>
    </input>

    <output>
        <output-file value="config/sumo_highway.net.xml"/>
    </output>

    <report>
        <no-warnings value="true"/>
    </report>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,6000.00,0.00" origBoundary="0.00,0.00,6000.00,0.00" projParameter="!"/>

    <edge id=":b_0" function="internal">
        <lane id=":b_0_0" index="0" speed="33.33" length="0.10" shape="400.00,-8.00 400.00,-8.00"/>
        <lane id=":b_0_1" index="1" speed="33.33" length="0.10" shape="400.00,-4.80 400.00,-4.80"/>
        <lane id=":b_0_2" index="2" speed="33.33" length="0.10" shape="400.00,-1.60 400.00,-1.60"/>
    </edge>

    <edge id="entry" from="a" to="b" priority="-1">
        <lane id="entry_0" index="0" speed="33.33" length="400.00" shape="0.00,-8.00 400.00,-8.00"/>
        <lane id="entry_1" index="1" speed="33.33" length="400.00" shape="0.00,-4.80 400.00,-4.80"/>
        <lane id="entry_2" index="2" speed="33.33" length="400.00" shape="0.00,-1.60 400.00,-1.60"/>
    </edge>
    <edge id="hw" from="b" to="c" priority="-1">
        <lane id="hw_0" index="0" speed="33.33" length="5600.00" shape="400.00,-8.00 6000.00,-8.00"/>
        <lane id="hw_1" index="1" speed="33.33" length="5600.00" shape="400.00,-4.80 6000.00,-4.80"/>
        <lane id="hw_2" index="2" speed="33.33" length="5600.00" shape="400.00,-1.60 6000.00,-1.60"/>
    </edge>

    <junction id="a" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-9.60"/>
    <junction id="b" type="priority" x="400.00" y="0.00" incLanes="entry_0 entry_1 entry_2" intLanes=":b_0_0 :b_0_1 :b_0_2" shape="400.00,0.00 400.00,-9.60 400.00,0.00">
        <request index="0" response="000" foes="000" cont="0"/>
        <request index="1" response="000" foes="000" cont="0"/>
        <request index="2" response="000" foes="000" cont="0"/>
    </junction>
    <junction id="c" type="dead_end" x="6000.00" y="0.00" incLanes="hw_0 hw_1 hw_2" intLanes="" shape="6000.00,-9.60 6000.00,0.00"/>

    <connection from="entry" to="hw" fromLane="0" toLane="0" via=":b_0_0" dir="s" state="M"/>
    <connection from="entry" to="hw" fromLane="1" toLane="1" via=":b_0_1" dir="s" state="M"/>
    <connection from="entry" to="hw" fromLane="2" toLane="2" via=":b_0_2" dir="s" state="M"/>

    <connection from=":b_0" to="hw" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":b_0" to="hw" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":b_0" to="hw" fromLane="2" toLane="2" dir="s" state="M"/>

</net>
