<?xml version="1.0" encoding="UTF-8"?>
<!-- Vehicle and person types. Sizes in metres; SPEC section 2 for the ego, the parked vehicle and the scripted
     pedestrians' 1 m x 1 m footprints. Colours as the figures draw them (docs/replay.md): the ego deep sky blue,
     the parked vehicle gold (the other parked vehicles goldenrod); a replay's screenshot is checked by them. The
     parked vehicles' class is custom1, the one class a kerbside parking lane allows (docs/sites.md). -->
<additional>
    <vType id="ego" vClass="passenger" length="4.60" width="1.85" minGap="0.5" color="0,191,255" guiShape="passenger"/>
    <vType id="parked" vClass="custom1" length="4.70" width="2.17" minGap="0.5" color="255,215,0" guiShape="passenger/van"/>
    <vType id="parked_car" vClass="custom1" length="4.50" width="1.80" minGap="0.5" color="218,165,32" guiShape="passenger/sedan"/>
    <vType id="parked_van" vClass="custom1" length="5.50" width="2.10" minGap="0.5" color="218,165,32" guiShape="passenger/van"/>
    <vType id="parked_bus" vClass="custom1" length="12.00" width="2.55" minGap="0.5" color="218,165,32" guiShape="bus"/>
    <vType id="car" vClass="passenger" length="4.50" width="1.80" minGap="2.5" maxSpeed="10.0" speedDev="0.1" color="255,200,0"/>
    <vType id="ped_scripted" vClass="pedestrian" length="1.0" width="1.0" minGap="0.25" color="255,0,0"/>
    <vType id="ped" vClass="pedestrian" length="0.5" width="0.5" minGap="0.25" speedDev="0.0" color="255,120,0"/>
</additional>
