<?xml version="1.0" encoding="UTF-8"?>
<!-- An explicit prioritised 3.0 m zebra crossing over the whole street, parking lanes included. -->
<connections>
    <crossing node="xwalk" edges="eb_approach wb_exit" priority="true" width="3.0"/>
</connections>
