<?xml version="1.0" encoding="UTF-8"?>
<!-- An explicit prioritised 3.0 m zebra crossing: cars yield to pedestrians on it (a guessed crossing would be 4 m
     wide and unprioritised). -->
<connections>
    <crossing node="xwalk" edges="wb_approach eb_exit" priority="true" width="3.0"/>
</connections>
