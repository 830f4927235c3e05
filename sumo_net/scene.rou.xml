<?xml version="1.0" encoding="UTF-8"?>
<!-- Only for viewing the scene in sumo-gui (sumo-gui -c sumo_net/fremont.sumocfg): the parked vehicle in the ego
     lane before the crosswalk and a Poisson flow of pedestrians crossing from both sidewalks. The co-simulation
     does not read this file; it loads scenarios through libsumo. -->
<routes>
    <route id="wb" edges="wb_approach wb_exit"/>
    <vehicle id="parked" type="parked" route="wb" depart="0" departPos="58.35" departSpeed="0">
        <stop lane="wb_approach_1" endPos="58.35" duration="100000" parking="false"/>
    </vehicle>
    <personFlow id="from_right" type="ped" begin="0" end="120" period="exp(0.05)" departPos="50">
        <walk from="wb_approach" to="eb_exit" arrivalPos="5"/>
    </personFlow>
    <personFlow id="from_left" type="ped" begin="0" end="120" period="exp(0.05)" departPos="5">
        <walk from="eb_exit" to="wb_approach" arrivalPos="50"/>
    </personFlow>
</routes>
