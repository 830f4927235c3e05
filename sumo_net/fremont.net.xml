<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T08:45:01.505966+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="fremont.nod.xml"/>
        <edge-files value="fremont.edg.xml"/>
        <connection-files value="fremont.con.xml"/>
    </input>

    <output>
        <output-file value="/work/main/sumo_net/fremont.net.xml"/>
        <output.street-names value="false"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
        <opposites.guess value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-196.27,-190.31,-63.22,-146.75" origBoundary="-196.27,-190.31,-63.22,-146.75" projParameter="!"/>

    <edge id=":east_w0" function="walkingarea">
        <lane id=":east_w0_0" index="0" allow="pedestrian" speed="2.78" length="9.20" width="2.00" shape="-64.34,-143.33 -64.96,-141.43 -61.48,-152.07 -62.10,-150.17"/>
    </edge>
    <edge id=":west_w0" function="walkingarea">
        <lane id=":west_w0_0" index="0" allow="pedestrian" speed="2.78" length="9.20" width="2.00" shape="-195.15,-193.73 -194.53,-195.63 -198.01,-184.99 -197.39,-186.89"/>
    </edge>
    <edge id=":xwalk_0" function="internal">
        <lane id=":xwalk_0_0" index="0" disallow="pedestrian" speed="10.00" length="3.00" width="3.60" shape="-120.32,-163.55 -123.18,-164.49">
            <neigh lane=":xwalk_1_0"/>
        </lane>
    </edge>
    <edge id=":xwalk_1" function="internal">
        <lane id=":xwalk_1_0" index="0" disallow="pedestrian" speed="10.00" length="3.00" width="3.60" shape="-122.06,-167.91 -119.20,-166.97">
            <neigh lane=":xwalk_0_0"/>
        </lane>
    </edge>
    <edge id=":xwalk_c0" function="crossing" crossingEdges="eb_exit wb_approach">
        <lane id=":xwalk_c0_0" index="0" allow="pedestrian" speed="2.78" length="7.20" width="3.00" shape="-120.07,-169.15 -122.31,-162.31" outlineShape="-118.64,-168.68 -120.88,-161.84 -123.74,-162.78 -121.50,-169.62"/>
    </edge>
    <edge id=":xwalk_w0" function="walkingarea">
        <lane id=":xwalk_w0_0" index="0" allow="pedestrian" speed="2.78" length="2.20" width="3.00" shape="-123.74,-162.78 -124.36,-160.87 -121.51,-159.94 -120.88,-161.84 -123.74,-162.78"/>
    </edge>
    <edge id=":xwalk_w1" function="walkingarea">
        <lane id=":xwalk_w1_0" index="0" allow="pedestrian" speed="2.78" length="2.20" width="3.00" shape="-121.50,-169.62 -118.64,-168.68 -118.02,-170.59 -120.87,-171.52 -121.50,-169.62"/>
    </edge>

    <edge id="eb_approach" from="west" to="xwalk" priority="-1">
        <lane id="eb_approach_0" index="0" allow="pedestrian" speed="10.00" length="77.50" width="2.00" shape="-194.84,-194.68 -121.18,-170.57"/>
        <lane id="eb_approach_1" index="1" disallow="pedestrian" speed="10.00" length="77.50" width="3.60" shape="-195.71,-192.02 -122.06,-167.91">
            <neigh lane="wb_exit_1"/>
        </lane>
    </edge>
    <edge id="eb_exit" from="xwalk" to="east" priority="-1">
        <lane id="eb_exit_0" index="0" allow="pedestrian" speed="10.00" length="59.50" width="2.00" shape="-118.33,-169.63 -61.79,-151.12"/>
        <lane id="eb_exit_1" index="1" disallow="pedestrian" speed="10.00" length="59.50" width="3.60" shape="-119.20,-166.97 -62.66,-148.46">
            <neigh lane="wb_approach_1"/>
        </lane>
    </edge>
    <edge id="wb_approach" from="east" to="xwalk" priority="-1">
        <lane id="wb_approach_0" index="0" allow="pedestrian" speed="10.00" length="59.50" width="2.00" shape="-64.65,-142.38 -121.20,-160.89"/>
        <lane id="wb_approach_1" index="1" disallow="pedestrian" speed="10.00" length="59.50" width="3.60" shape="-63.78,-145.04 -120.32,-163.55">
            <neigh lane="eb_exit_1"/>
        </lane>
    </edge>
    <edge id="wb_exit" from="xwalk" to="west" priority="-1">
        <lane id="wb_exit_0" index="0" allow="pedestrian" speed="10.00" length="77.50" width="2.00" shape="-124.05,-161.83 -197.70,-185.94"/>
        <lane id="wb_exit_1" index="1" disallow="pedestrian" speed="10.00" length="77.50" width="3.60" shape="-123.18,-164.49 -196.83,-188.60">
            <neigh lane="eb_approach_1"/>
        </lane>
    </edge>

    <junction id="east" type="dead_end" x="-63.22" y="-146.75" incLanes="eb_exit_0 eb_exit_1" intLanes="" shape="-63.22,-146.75 -61.48,-152.07 -63.22,-146.75"/>
    <junction id="west" type="dead_end" x="-196.27" y="-190.31" incLanes="wb_exit_0 wb_exit_1" intLanes="" shape="-196.27,-190.31 -198.01,-184.99 -196.27,-190.31"/>
    <junction id="xwalk" type="priority" x="-121.19" y="-165.73" incLanes="wb_approach_0 wb_approach_1 eb_approach_0 eb_approach_1 :xwalk_w1_0" intLanes=":xwalk_0_0 :xwalk_1_0 :xwalk_c0_0" shape="-121.51,-159.94 -118.02,-170.59 -120.87,-171.52 -124.36,-160.87">
        <request index="0" response="100" foes="100" cont="0"/>
        <request index="1" response="100" foes="100" cont="0"/>
        <request index="2" response="000" foes="011" cont="0"/>
    </junction>

    <connection from="eb_approach" to="eb_exit" fromLane="1" toLane="1" via=":xwalk_1_0" dir="s" state="m"/>
    <connection from="wb_approach" to="wb_exit" fromLane="1" toLane="1" via=":xwalk_0_0" dir="s" state="m"/>

    <connection from=":xwalk_0" to="wb_exit" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":xwalk_1" to="eb_exit" fromLane="0" toLane="1" dir="s" state="M"/>

    <connection from=":east_w0" to="wb_approach" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="eb_exit" to=":east_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":west_w0" to="eb_approach" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="wb_exit" to=":west_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":xwalk_c0" to=":xwalk_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":xwalk_w0" to="wb_exit" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="wb_approach" to=":xwalk_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":xwalk_w1" to=":xwalk_c0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":xwalk_w1" to="eb_exit" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="eb_approach" to=":xwalk_w1" fromLane="0" toLane="0" dir="s" state="M"/>
</net>
